"""``shm-sim study``: crossings/s through ``simulate_passages``, DAF/s, and the default study's wall time.

Measured in one process, one core (BLAS single-threaded), after a warm-up that builds the modes:

1. ``simulate_passages`` on 60 reference-traffic rows (5-axle truck, payload +-20 %, speed
   N(22, 2), lateral sd 0.2 m, class A road; batched engine, records with the 2 s free-vibration
   tail): crossings/s. Baselines beside it, the single-crossing solver ``vbi.simulate_crossing`` on
   the same rows' vehicles, speeds and lanes, with the same 2 s tail (what the study would cost on
   the single engine) and without it (the study before issue 12); the batched engine's target,
   300 crossings/s/core, is printed too (it is for shared vehicles, which study traffic has not).
2. ``passage_dafs``: noisy copies measured per second, unfiltered and with the 20 Hz pre-filter;
   ``passage_measurements``: the same with f1 from the tail (``app.analysis.f1.estimate_f1``).
3. The default study's wall time: a run on ``--fraction`` of the default pool size (default 0.1),
   extrapolated linearly in the pool size for the pool phase (crossings and DAF) and in windows
   for the windows phase (stated as an extrapolation), unless ``--full`` runs the default study.

Run: ``.venv/bin/python bench/bench_study.py [--fraction 0.1 | --full]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from app.analysis.static_estimate import filter_span_samples
from simulator import scenario as scen
from simulator import vbi
from simulator.study import StudyConfig, passage_dafs, run_study, simulate_passages
from simulator.study.config import HEALTHY
from simulator.study.engine import TAIL_S, _vehicle, passage_measurements, state_scenario
from simulator.traffic import LANE_CENTRES_M, draw_traffic

N_ROWS = 60
TARGET_BATCHED_PER_S = 300.0
TARGET_STUDY_S = 600.0


def _load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--fraction", type=float, default=0.1)
    parser.add_argument("--full", action="store_true")
    args = parser.parse_args()
    print(f"load before: {_load()}")
    draws = draw_traffic(np.random.default_rng(0), 1, N_ROWS)
    simulate_passages(HEALTHY, draws.take(np.arange(3)))  # warm-up: modes, road, vehicles
    start = time.perf_counter()
    records = simulate_passages(HEALTHY, draws)
    boundary_s = time.perf_counter() - start
    built = scen.build(state_scenario(HEALTHY))
    single_s = {}
    for tail_s in (TAIL_S, 0.0):
        start = time.perf_counter()
        for i in range(N_ROWS):
            vehicle = _vehicle(str(draws.vehicle[i]), round(float(draws.payload_factor[i]), 3))
            y_m = LANE_CENTRES_M[0] + float(draws.lateral_offset_m[i])
            vbi.simulate_crossing(
                built.solver,
                vehicle,
                float(draws.speed_m_s[i]),
                built.road,
                lane_centre_y_m=y_m,
                tail_s=tail_s,
            )
        single_s[tail_s] = time.perf_counter() - start
    print(
        f"simulate_passages (batched, {TAIL_S:g} s tail): {N_ROWS / boundary_s:6.1f} crossings/s   "
        f"baseline simulate_crossing, same rows, {TAIL_S:g} s tail: {N_ROWS / single_s[TAIL_S]:6.1f} crossings/s, "
        f"no tail: {N_ROWS / single_s[0.0]:6.1f} crossings/s   "
        f"batched-engine target: {TARGET_BATCHED_PER_S:.0f} crossings/s/core"
    )
    span = filter_span_samples(1000.0, built.f1_hz())
    rng = np.random.default_rng(1)
    for cutoffs in ((None,), (20.0,)):
        start = time.perf_counter()
        for r in records:
            passage_dafs(
                r,
                noise_relative_to_peak=0.02,
                n_noise=8,
                cutoffs_hz=cutoffs,
                span_samples=span,
                sampling_rate_hz=1000.0,
                rng=rng,
            )
        el = time.perf_counter() - start
        print(f"passage_dafs, pre-filter {cutoffs[0]}: {8 * N_ROWS / el:7.0f} noisy passages/s")
    start = time.perf_counter()
    for r in records:
        passage_measurements(
            r,
            noise_relative_to_peak=0.02,
            n_noise=8,
            cutoffs_hz=(None, 5.0, 10.0, 20.0),
            span_samples=span,
            sampling_rate_hz=1000.0,
            rng=rng,
        )
    el = time.perf_counter() - start
    print(f"passage_measurements (4 cut-offs and f1): {8 * N_ROWS / el:7.0f} noisy passages/s")

    default = StudyConfig()
    if args.full:
        result = run_study(default, progress_enabled=False)
        print(
            f"default study: {result.elapsed_s:.0f} s measured (target {TARGET_STUDY_S:.0f} s); phases {result.timings_s}"
        )
    else:
        f = args.fraction
        small = replace(
            default,
            n_crossings=max(20, round(default.n_crossings * f)),
            healthy_windows=max(20, round(default.healthy_windows * f)),
            damaged_windows=max(10, round(default.damaged_windows * f)),
        )
        result = run_study(small, progress_enabled=False)
        t = result.timings_s
        pool_scale = default.n_crossings / small.n_crossings
        window_scale = (default.healthy_windows + default.damaged_windows) / (
            small.healthy_windows + small.damaged_windows
        )
        estimate = (
            t["modal analysis"]
            + t["crossings and DAF"] * pool_scale
            + t["windows, DI and score"] * window_scale
        )
        print(
            f"study at {f:g} of the default size: {result.elapsed_s:.0f} s (phases "
            + ", ".join(f"{k} {v:.1f} s" for k, v in t.items())
            + f"); default extrapolated: {estimate:.0f} s (target {TARGET_STUDY_S:.0f} s, {default.workers} workers)"
        )
    print(f"load after: {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
