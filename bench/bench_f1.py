"""f1 per passage: median time of `estimate_f1` beside the worker's existing analysis step.

Record: the paper's truck at 16 m/s over the synthetic bridge (tests/synthetic.py), 15 sensors,
the crossing (2,069 samples to the tail's start) plus a 2 s free-vibration tail at 1 kHz, float32,
2 % white noise. Printed in the same run:

* ``estimate_f1`` on that record (tail start from the layout, `tail_start_index`), and alone the
  tail detection from the data (`tail_start_from_static`), which the worker needs only for records
  without the vendor's layout;
* ``analyse_passage`` (MAF, DAF, bin, class: the worker's analysis today) on the same record and on
  the crossing alone, the baseline the f1 step adds to;
* the refinement step alone on the same decimated, combined series and the same start: the
  variable-projection fit `estimate_f1` uses, beside two baselines for the same 5-parameter
  model, the hand-written 5-parameter Levenberg-Marquardt it replaced (kept here) and
  ``scipy.optimize.least_squares`` (why neither is used), with the distance between their minima;
* the worker's analysis step (`app.worker.processing.analyse_one`: decode the stored trace row,
  as ingestion compresses it, then DAF, bin, class and now f1) with the f1 step and with it
  replaced by a no-op, on the same claimed passage, in wall and in thread CPU time;
* the target from issue 12: f1 adds under 0.3 ms per passage.

With one BLAS thread, as deployed (set before numpy is imported, unless the environment says
otherwise). Run: ``.venv/bin/python bench/bench_f1.py``
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    # One BLAS thread, as the Dockerfile runs the worker: on 2 cores, OpenBLAS's helper threads
    # spinning after a product took CPU from the timed thread (at load 4-6, 1.9 instead of 1.2 ms
    # for the worker step without f1, 2.5 instead of 1.5 with it).
    os.environ.setdefault(_var, "1")

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.analysis import f1 as f1_module
from app.analysis.f1 import estimate_f1, tail_start_from_static, tail_start_index
from app.analysis.passage import analyse_passage
from app.db.repositories.passages import trace_columns
from app.db.repositories.queue import ClaimedPassage, ClaimedTrace
from app.services.damage_index import SensorLayout
from app.worker import processing as worker_processing
from tests.synthetic import F1_HZ, PAPER_TRUCK_AXLE_SPACINGS_M, SENSORS, SPAN_M, synthetic_passage

RATE_HZ = 1000.0
SPEED_M_S = 16.0
TAIL_S = 2.0
NOISE_FRACTION = 0.02
TARGET_MS = 0.3
REPEATS = 2000


def median_ms(function, repeats: int = REPEATS) -> float:
    """Median wall time of one call, ms (a few warm-up calls first)."""
    for _ in range(5):
        function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def model_and_jacobian(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``exp(-alpha t)(a cos wt + b sin wt)`` and the 5-parameter model's Jacobian transposed, (5, m).

    ``p = (a, b, c, alpha, w)``; the model is the oscillation plus ``c``. For the baselines below.
    """
    a, b, _, alpha, w = p
    phasor = np.exp((w * 1j - alpha) * t)
    jac_t = np.empty((5, t.size))
    cos, sin = jac_t[0], jac_t[1]
    cos[:] = phasor.real
    sin[:] = phasor.imag
    jac_t[2] = 1.0
    oscillation = a * cos + b * sin
    np.multiply(t, oscillation, out=jac_t[3])
    jac_t[3] *= -1.0
    np.multiply(t, b * cos - a * sin, out=jac_t[4])
    return oscillation, jac_t


def previous_refinement(y: np.ndarray, t: np.ndarray, omega0: float) -> float:
    """Baseline refinement: the hand-written 5-parameter Levenberg-Marquardt that `estimate_f1` used
    before its variable-projection fit (same start, same stopping rule: a step under 0.01 standard
    errors), kept here to time beside it. Returns the fitted w, rad/s."""
    alpha0 = 0.02 * omega0
    phasor = np.exp((omega0 * 1j - alpha0) * t)
    basis_t = np.vstack((phasor.real, phasor.imag, np.ones_like(t)))
    linear = np.linalg.solve(basis_t @ basis_t.T, basis_t @ y)
    p = np.array([linear[0], linear[1], linear[2], alpha0, omega0])
    oscillation, jac_t = model_and_jacobian(p, t)
    residual = y - oscillation - p[2]
    rss = float(residual @ residual)
    energy = float(y @ y)
    lam = 1e-6
    diagonal = np.diag_indices(5)
    for _ in range(40):
        jtj = jac_t @ jac_t.T
        damped = jtj.copy()
        damped[diagonal] *= 1.0 + lam
        step = np.linalg.solve(damped, jac_t @ residual)
        trial = p + step
        trial_oscillation, trial_jac_t = model_and_jacobian(trial, t)
        trial_residual = y - trial_oscillation - trial[2]
        trial_rss = float(trial_residual @ trial_residual)
        if trial_rss < rss:
            p, jac_t, residual, rss = trial, trial_jac_t, trial_residual, trial_rss
            lam = max(lam * 0.1, 1e-9)
            if float(step @ (jtj @ step)) <= 1e-4 * rss / (y.size - 5) + 1e-24 * energy:
                break
        else:
            lam = 1e-3 if lam < 1e-3 else lam * 10.0
            if lam > 1e8:
                break
    return abs(float(p[4]))


def scipy_refinement(y: np.ndarray, t: np.ndarray, omega0: float) -> float:
    """Baseline refinement: the same 5-parameter model by scipy's least_squares, analytic Jacobian."""

    def residual(p):
        oscillation, _ = model_and_jacobian(p, t)
        return oscillation + p[2] - y

    def jacobian(p):
        return model_and_jacobian(p, t)[1].T

    phasor = np.exp((omega0 * 1j - 0.02 * omega0) * t)
    basis = np.column_stack((phasor.real, phasor.imag, np.ones_like(t)))
    linear = np.linalg.lstsq(basis, y, rcond=None)[0]
    x0 = [linear[0], linear[1], linear[2], 0.02 * omega0, omega0]
    return abs(float(least_squares(residual, x0, jac=jacobian, method="lm").x[4]))


def worker_step_ms(strain: np.ndarray) -> tuple[float, float, float, float, float | None]:
    """Median of `analyse_one` on one claimed passage with f1 and with f1 replaced by a no-op, ms:
    wall time, then the thread's CPU time (which a busy machine's other processes, descheduling
    this one in the middle of a 2 ms call, do not inflate)."""
    from datetime import UTC, datetime

    codes = [s.code for s in SENSORS]
    trace = ClaimedTrace(passage_id=1, sensor_codes=codes, **trace_columns(strain))  # as claimed
    claimed = ClaimedPassage(
        passage_id=1,
        bridge_id=1,
        measured_at=datetime(2026, 12, 1, tzinfo=UTC),
        speed_m_s=SPEED_M_S,
        axle_spacings_m=list(PAPER_TRUCK_AXLE_SPACINGS_M),
        sampling_rate_hz=RATE_HZ,
        n_samples=strain.shape[1],
        multiple_presence=False,
        temperature_c=10.0,
        f1_hz=F1_HZ,
        span_m=SPAN_M,
        velocity_bin_m_s=0.3,
        window_s=86400,
        prefilter_cutoff_hz=None,
        trace=trace,
    )
    layout = SensorLayout(tuple(range(1, len(codes) + 1)), tuple(codes), tuple(s.group for s in SENSORS))
    with_f1 = worker_processing.analyse_one(claimed, layout, False)
    real = worker_processing.passage_f1
    skipped = f1_module.F1Estimate(None, None, None, None, None, None, 0, "skipped")

    def no_f1(strain: np.ndarray, passage: ClaimedPassage) -> f1_module.F1Estimate:
        return skipped

    # Interleaved, one call with f1 then one without, so that a change of the machine's load
    # during the run falls on both alike.
    times: dict[bool, list[float]] = {True: [], False: []}
    cpu_times: dict[bool, list[float]] = {True: [], False: []}
    try:
        for i in range(REPEATS + 10):
            for f1_on in (True, False):
                worker_processing.passage_f1 = real if f1_on else no_f1
                begin_cpu = time.thread_time()
                begin = time.perf_counter()
                worker_processing.analyse_one(claimed, layout, False)
                end = time.perf_counter()
                end_cpu = time.thread_time()
                if i >= 10:
                    times[f1_on].append(end - begin)
                    cpu_times[f1_on].append(end_cpu - begin_cpu)
    finally:
        worker_processing.passage_f1 = real
    return (
        statistics.median(times[True]) * 1e3,
        statistics.median(times[False]) * 1e3,
        statistics.median(cpu_times[True]) * 1e3,
        statistics.median(cpu_times[False]) * 1e3,
        with_f1.f1_hz,
    )


def f1_after_decode_ms(strain: np.ndarray) -> tuple[float, float]:
    """Median of the worker's f1 step alone, timed right after a fresh decode of the trace row
    (as in `analyse_one`) and repeated on one decoded record (warm caches), ms.

    The gap between the two is what the worker's f1 costs beyond the estimator's own warm time:
    the decode (zstd, 60,000 samples) evicts the estimator's code and data from the caches.
    """
    codes = [s.code for s in SENSORS]
    trace = ClaimedTrace(passage_id=1, sensor_codes=codes, **trace_columns(strain))  # as claimed
    start = tail_start_index(RATE_HZ, SPEED_M_S, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M)
    fresh, warm = [], []
    decoded = worker_processing.decode_trace(trace, strain.shape[1])
    for i in range(REPEATS + 10):
        again = worker_processing.decode_trace(trace, strain.shape[1])
        begin = time.perf_counter()
        estimate_f1(again, RATE_HZ, start)
        middle = time.perf_counter()
        estimate_f1(decoded, RATE_HZ, start)
        estimate_f1(decoded, RATE_HZ, start)  # the first of two on one record may still be cold
        end = time.perf_counter()
        if i >= 10:
            fresh.append(middle - begin)
            warm.append((end - middle) / 2)
    return statistics.median(fresh) * 1e3, statistics.median(warm) * 1e3


def main() -> None:
    start = tail_start_index(RATE_HZ, SPEED_M_S, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M)
    passage = synthetic_passage(SPEED_M_S, n_samples=start + int(TAIL_S * RATE_HZ), f1_hz=4.2401)
    peak = np.abs(passage.static_microstrain).max(axis=1, keepdims=True)
    noise = np.random.default_rng(1).normal(size=passage.total_microstrain.shape) * NOISE_FRACTION * peak
    strain = (passage.total_microstrain + noise).astype(np.float32)
    crossing = strain[:, :start]

    result = estimate_f1(strain, RATE_HZ, start)
    assert result.f1_hz is not None, result.reason

    # The series the fit sees, for the scipy baseline (same decimation and combination).
    q = int(RATE_HZ // (4.0 * f1_module.DEFAULT_BAND_HZ[1]))
    tail = strain[:, start : start + (strain.shape[1] - start) // q * q]
    y = f1_module._combine(tail, f1_module._decimate(tail, q))
    m = y.size
    t = (np.arange(m) - 0.5 * (m - 1)) / (RATE_HZ / q)
    omega_start = 2 * math.pi * f1_module._fft_start(y, RATE_HZ / q, f1_module.DEFAULT_BAND_HZ)
    omega_fit = 2 * math.pi * result.damped_frequency_hz
    omega_scipy = scipy_refinement(y, t, omega_start)
    omega_previous = previous_refinement(y, t, omega_start)
    se_omega = 2 * math.pi * result.standard_error_hz

    t_f1 = median_ms(lambda: estimate_f1(strain, RATE_HZ, start))
    t_detect = median_ms(lambda: tail_start_from_static(strain, RATE_HZ, F1_HZ), repeats=REPEATS // 4)
    t_analyse_full = median_ms(
        lambda: analyse_passage(strain, RATE_HZ, F1_HZ, SPEED_M_S, 0.3, PAPER_TRUCK_AXLE_SPACINGS_M)
    )
    t_analyse_crossing = median_ms(
        lambda: analyse_passage(crossing, RATE_HZ, F1_HZ, SPEED_M_S, 0.3, PAPER_TRUCK_AXLE_SPACINGS_M)
    )
    t_refine = median_ms(lambda: f1_module._fit_damped_sinusoid(y, t, omega_start, 0.02 * omega_start))
    t_previous = median_ms(lambda: previous_refinement(y, t, omega_start))
    t_scipy = median_ms(lambda: scipy_refinement(y, t, omega_start), 300)
    t_worker_with, t_worker_without, cpu_worker_with, cpu_worker_without, worker_f1_hz = worker_step_ms(
        strain
    )
    t_fresh, t_warm = f1_after_decode_ms(strain)

    load = os.getloadavg()
    print(
        f"f1 per passage, {strain.shape[0]} sensors x {strain.shape[1]} samples float32 at {RATE_HZ:g} Hz "
        f"({start} to the tail + {TAIL_S:g} s tail), {NOISE_FRACTION:.0%} noise; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores"
    )
    print(
        f"  estimate: f1 {result.f1_hz:.4f} Hz (true 4.2401) +- {result.standard_error_hz:.4f} Hz, "
        f"zeta {result.damping_ratio:.4f}, SNR {result.snr_db:.1f} dB, {result.n_samples} tail samples "
        f"decimated by {q} to {m}"
    )
    print(f"  estimate_f1                       median {t_f1:8.3f} ms/passage")
    print(f"  tail_start_from_static (optional) median {t_detect:8.3f} ms/passage")
    print(f"  baseline analyse_passage, same record   median {t_analyse_full:8.3f} ms/passage")
    print(f"  baseline analyse_passage, crossing only median {t_analyse_crossing:8.3f} ms/passage")
    print(
        f"  f1 adds {t_f1 / t_analyse_full:.0%} to the analysis of the same record "
        f"(target < {TARGET_MS:.1f} ms: {'met' if t_f1 < TARGET_MS else 'NOT met'})"
    )
    print(
        f"  worker analyse_one (decode + analysis) with f1    median {t_worker_with:8.3f} ms/passage "
        f"(thread CPU {cpu_worker_with:.3f} ms; f1 {worker_f1_hz:.4f} Hz)"
    )
    print(
        f"  baseline worker analyse_one, f1 step a no-op     median {t_worker_without:8.3f} ms/passage "
        f"(thread CPU {cpu_worker_without:.3f} ms)"
    )
    added_ms = t_worker_with - t_worker_without
    added_cpu_ms = cpu_worker_with - cpu_worker_without
    print(
        f"  f1 adds {added_ms:.3f} ms per passage to the worker's analysis step, {added_cpu_ms:.3f} ms "
        f"of CPU (target < {TARGET_MS:.1f} ms: {'met' if added_ms < TARGET_MS else 'NOT met'}; "
        f"in CPU time {'met' if added_cpu_ms < TARGET_MS else 'NOT met'})"
    )
    print(
        f"  where it goes: estimate_f1 on the decoded record right after its decode median {t_fresh:8.3f} ms, "
        f"on one decoded record again and again {t_warm:8.3f} ms"
    )
    print(
        f"  refinement alone, same series and start: variable projection (estimate_f1's) median "
        f"{t_refine:8.3f} ms; baselines: the previous 5-parameter Levenberg-Marquardt {t_previous:8.3f} ms, "
        f"scipy least_squares {t_scipy:8.3f} ms (same minimum: |d omega| {abs(omega_previous - omega_fit) / se_omega:.1e} "
        f"and {abs(omega_scipy - omega_fit) / se_omega:.1e} standard errors)"
    )


if __name__ == "__main__":
    main()
