"""f1 from the free-vibration tail: efficiency against the Cramér-Rao bound, realistic passages,
rejection reasons, the tail's start, and the window aggregate.

The Cramér-Rao bound is computed here from the Fisher information of the 4-parameter model
``A exp(-alpha t) cos(w t + phi)`` in white Gaussian noise, ``I = J^T J / sigma^2`` with the analytic
Jacobian ``J`` over the raw samples, and is itself checked against the closed form for an undamped
real sinusoid (Kay, Fundamentals of Statistical Signal Processing I, 1993, example 3.14:
``var(f) >= 12 / ((2 pi)^2 eta N (N^2 - 1))`` cycles/sample, ``eta = A^2 / (2 sigma^2)``).
"""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

import app.analysis.f1 as f1_module
from app.analysis.f1 import (
    REASON_NOT_FREE_VIBRATION,
    REASON_TAIL_TOO_SHORT,
    REASON_TOO_NOISY,
    aggregate_f1,
    estimate_f1,
    exit_time_s,
    tail_start_from_static,
    tail_start_index,
)
from tests.synthetic import PAPER_TRUCK_AXLE_SPACINGS_M, SENSORS, SPAN_M, synthetic_passage

RATE_HZ = 1000.0
TAIL_S = 2.0
# The simulator's modal analysis: healthy, 30 % full-through, 10 % part-through.
MODAL_F1_HZ = (4.2401, 4.0179, 4.2100)


def damped_cosine(t_s, amplitude, alpha_per_s, omega_rad_s, phase_rad):
    return amplitude * np.exp(-alpha_per_s * t_s) * np.cos(omega_rad_s * t_s + phase_rad)


def crb_covariance(t_s, amplitude, alpha_per_s, omega_rad_s, phase_rad, sigma):
    """Inverse Fisher information of (A, alpha, w, phi) for the damped cosine in white noise."""
    envelope = np.exp(-alpha_per_s * t_s)
    cos = envelope * np.cos(omega_rad_s * t_s + phase_rad)
    sin = envelope * np.sin(omega_rad_s * t_s + phase_rad)
    jac = np.column_stack((cos, -t_s * amplitude * cos, -t_s * amplitude * sin, -amplitude * sin))
    return np.linalg.inv(jac.T @ jac / sigma**2)


def test_fisher_bound_matches_the_closed_form_for_an_undamped_sinusoid():
    n, sigma, amplitude = 2000, 0.3, 1.0
    t_s = np.arange(n) / RATE_HZ
    omega = 2 * math.pi * 4.25  # 8.5 cycles, well away from 0 and Nyquist
    var_omega = crb_covariance(t_s, amplitude, 0.0, omega, 0.4, sigma)[2, 2]
    eta = amplitude**2 / (2 * sigma**2)
    var_f_cycles_per_sample = 12.0 / ((2 * math.pi) ** 2 * eta * n * (n**2 - 1))
    kay_var_omega = (2 * math.pi * RATE_HZ) ** 2 * var_f_cycles_per_sample
    assert var_omega == pytest.approx(kay_var_omega, rel=0.02)


@pytest.mark.parametrize("sigma", [0.05, 0.4])
def test_closed_form_damped_sinusoid_is_recovered_within_twice_the_cramer_rao_bound(sigma):
    # 4.24 Hz, 3 % damping, 2 s at 1 kHz, 200 noise seeds. sigma 0.05 gives an output SNR of
    # about 48 dB, 0.4 about 30 dB (both above the 20 dB threshold, so none is rejected).
    f_hz, zeta, amplitude, phase = 4.24, 0.03, 1.0, 0.3
    omega_n = 2 * math.pi * f_hz
    alpha, omega_d = zeta * omega_n, omega_n * math.sqrt(1 - zeta**2)
    t_s = np.arange(int(TAIL_S * RATE_HZ)) / RATE_HZ
    clean = damped_cosine(t_s, amplitude, alpha, omega_d, phase)
    crb_sd = math.sqrt(crb_covariance(t_s, amplitude, alpha, omega_d, phase, sigma)[2, 2])
    estimates, errors = [], []
    for seed in range(200):
        noisy = clean + np.random.default_rng(seed).normal(0.0, sigma, t_s.size)
        result = estimate_f1(noisy, RATE_HZ, 0)
        assert result.reason is None, result.reason
        estimates.append(2 * math.pi * result.damped_frequency_hz)
        errors.append(result.standard_error_hz)
    estimates_rad_s = np.array(estimates)
    empirical_sd = float(estimates_rad_s.std(ddof=1))
    bias = float(estimates_rad_s.mean()) - omega_d
    # Negligible bias: a quarter of the bound is 3.5 standard errors of the mean of 200.
    assert abs(bias) < 0.25 * crb_sd
    # Efficient: within 2x the bound; and not below it (0.8 allows the sd's own 5 % sampling
    # error), which would mean the bound or the test's noise is wrong.
    assert 0.8 * crb_sd < empirical_sd < 2.0 * crb_sd
    # The reported standard error (of f1 = hypot(w, alpha) / 2 pi, which moves with w up to
    # 1 / sqrt(1 - zeta^2)) is honest: on average within 25 % of the spread.
    assert np.mean(errors) * 2 * math.pi == pytest.approx(empirical_sd, rel=0.25)


def test_noise_free_damped_sinusoid_is_recovered_exactly_through_decimation_and_combination():
    # Block means are linear and time-invariant: exp(s t) stays exp(s t), so frequency and decay
    # survive the decimation exactly, whatever the gauges' gains and signs.
    f_hz, alpha = 4.24, 0.8
    t_s = np.arange(2000) / RATE_HZ
    ring = damped_cosine(t_s, 1.0, alpha, 2 * math.pi * f_hz, 0.7)
    result = estimate_f1(np.outer([1.0, 2.5, -0.4, 0.1], ring) + 3.0, RATE_HZ, 0)
    assert result.damped_frequency_hz == pytest.approx(f_hz, rel=1e-10)
    assert result.f1_hz == pytest.approx(math.hypot(2 * math.pi * f_hz, alpha) / (2 * math.pi), rel=1e-10)
    assert result.damping_ratio == pytest.approx(alpha / math.hypot(2 * math.pi * f_hz, alpha), rel=1e-8)
    assert result.n_samples == 2000 and result.n_cycles == pytest.approx(8.48, rel=1e-9)


def test_constant_tail_has_no_oscillation():
    result = estimate_f1(np.full((3, 3000), 5.0), RATE_HZ, 1000)
    assert result.f1_hz is None and result.reason.startswith(REASON_TOO_NOISY)


def test_fit_reaches_the_same_minimum_as_scipy_least_squares():
    # One channel sampled at 40 Hz with a 10 Hz band: no decimation (q = 1), so the estimator's
    # series is the record itself and scipy can fit the same 5-parameter model independently.
    rate_hz = 40.0
    t_s = np.arange(120) / rate_hz
    rng = np.random.default_rng(3)
    record = 2.0 + damped_cosine(t_s, 1.5, 0.9, 2 * math.pi * 4.1, 1.0) + rng.normal(0, 0.1, t_s.size)
    result = estimate_f1(record, rate_hz, 0, band_hz=(0.5, 10.0))
    assert result.reason is None

    def residual(p):
        a, b, c, alpha, w = p
        return np.exp(-alpha * t_s) * (a * np.cos(w * t_s) + b * np.sin(w * t_s)) + c - record

    reference = least_squares(residual, x0=[1.0, 0.0, 0.0, 0.5, 2 * math.pi * 4.0], method="lm", xtol=1e-14)
    alpha_ref, omega_ref = reference.x[3], abs(reference.x[4])
    # The same minimum to a hundredth of a standard error (the stopping rule stops after a step
    # under a hundredth; what is left after that step is far smaller).
    se_rad_s = 2 * math.pi * result.standard_error_hz
    assert 2 * math.pi * result.damped_frequency_hz == pytest.approx(omega_ref, abs=0.01 * se_rad_s)
    assert 2 * math.pi * result.f1_hz == pytest.approx(math.hypot(omega_ref, alpha_ref), abs=0.01 * se_rad_s)
    assert result.damping_ratio == pytest.approx(alpha_ref / math.hypot(omega_ref, alpha_ref), rel=1e-3)


def test_band_power_from_the_dft_rows_is_the_fft_power(monkeypatch):
    # Short series take the DFT's rows (one product), long ones the FFT; both are |FFT|^2.
    y = np.random.default_rng(6).normal(size=100)
    by_rows = f1_module._band_power(y, 256, 2, 61)
    monkeypatch.setattr(f1_module, "_MAX_DFT_ENTRIES", 0)
    by_fft = f1_module._band_power(y, 256, 2, 61)
    np.testing.assert_allclose(by_rows, by_fft, rtol=1e-9, atol=1e-12 * float(by_fft.max()))
    # And by hand at one bin: |sum y_n exp(-2 pi i k n / N)|^2, k = 2 + 10.
    by_hand = abs(np.sum(y * np.exp(-2j * np.pi * 12 * np.arange(100) / 256))) ** 2
    assert by_rows[10] == pytest.approx(by_hand, rel=1e-10)


def passage_with_tail(f1_hz, speed_m_s, seed, *, tail_s=TAIL_S, noise_fraction=0.02):
    """Synthetic truck passage (influence lines + damped mode from the entry, tests/synthetic.py)
    running `tail_s` past the tail's start, with white noise of `noise_fraction` of each gauge's
    static peak. Returns (strain, tail start index)."""
    start = tail_start_index(RATE_HZ, speed_m_s, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M)
    passage = synthetic_passage(
        speed_m_s, n_samples=start + int(tail_s * RATE_HZ), f1_hz=f1_hz, damping_ratio=0.03
    )
    peak = np.abs(passage.static_microstrain).max(axis=1, keepdims=True)
    noise = np.random.default_rng(seed).normal(size=passage.total_microstrain.shape) * noise_fraction * peak
    return (passage.total_microstrain + noise).astype(np.float32), start


def estimate_tail(strain, start):
    return estimate_f1(strain, RATE_HZ, start)


@pytest.mark.parametrize("f1_hz", MODAL_F1_HZ)
def test_realistic_passages_bias_under_0_2_percent(f1_hz):
    # 100 passages at speeds 10-25 m/s (the free vibration left at the exit shrinks with the
    # crossing time: 0.8-2 % of the static peak, the same order as the 2 % noise).
    speeds = np.random.default_rng(11).uniform(10.0, 25.0, 100)
    results = [estimate_tail(*passage_with_tail(f1_hz, float(v), seed)) for seed, v in enumerate(speeds)]
    assert all(r.reason is None for r in results), [r.reason for r in results if r.reason]
    values = np.array([r.f1_hz for r in results])
    errors = np.array([r.standard_error_hz for r in results])
    relative = values / f1_hz - 1.0
    # Bias: the mean of 100 (standard error ~0.02 %) under 0.2 %; spread per passage 0.1-0.2 %.
    assert abs(relative.mean()) < 0.002
    assert float(relative.std()) < 0.002
    # The reported standard errors (0.06 % at 25 m/s to 0.3 % at 10 m/s, where less free
    # vibration is left) describe the errors: normalised errors have unit sd and no outlier.
    normalised = (values - f1_hz) / errors
    assert float(np.std(normalised)) == pytest.approx(1.0, abs=0.2)
    assert float(np.abs(normalised).max()) < 4.5
    assert np.all(np.abs([r.damping_ratio for r in results]) < 0.06)


def test_daily_aggregate_of_300_passages_has_standard_error_under_0_1_percent():
    f1_hz = MODAL_F1_HZ[0]
    speeds = np.random.default_rng(5).uniform(10.0, 25.0, 300)
    results = [
        estimate_tail(*passage_with_tail(f1_hz, float(v), 1000 + seed)) for seed, v in enumerate(speeds)
    ]
    day = aggregate_f1([r.f1_hz for r in results], [r.standard_error_hz for r in results])
    assert day.count >= 290
    assert day.standard_error_hz <= 0.001 * f1_hz
    assert abs(day.f1_hz - f1_hz) < max(4 * day.standard_error_hz, 0.0002 * f1_hz)


def test_first_torsion_mode_of_equal_amplitude_does_not_bias_f1():
    # The plate's second mode, first torsion at 13.72 Hz (DESIGN), antisymmetric across the deck
    # (cos(pi y / 9 m)), 3 % damping, as large at the exit as the first mode.
    y_m = np.array([s.y_m for s in SENSORS])
    shape = np.cos(math.pi * y_m / 9.0)[:, np.newaxis]
    omega_2 = 2 * math.pi * 13.72
    errors = []
    for seed in range(40):
        speed = float(np.random.default_rng(seed).uniform(10.0, 25.0))
        strain, start = passage_with_tail(4.2401, speed, seed)
        first_mode_size = float(np.median(strain[:, start : start + 300].std(axis=1)))
        t_s = np.clip((np.arange(strain.shape[1]) - start) / RATE_HZ, 0.0, None)
        torsion = first_mode_size * shape * damped_cosine(t_s, 1.0, 0.03 * omega_2, omega_2, 1.0)
        result = estimate_f1(strain + torsion.astype(np.float32), RATE_HZ, start)
        assert result.reason is None, result.reason
        errors.append(result.f1_hz / 4.2401 - 1.0)
    assert abs(float(np.mean(errors))) < 0.002
    assert float(np.std(errors)) < 0.002


def test_sensor_signs_scales_and_a_dead_gauge_do_not_matter():
    strain, start = passage_with_tail(4.2401, 18.0, 7)
    reference = estimate_f1(strain, RATE_HZ, start)
    altered = strain.astype(np.float64)
    altered[3] *= -1.0  # a gauge wired in reverse
    altered[7] *= 1000.0  # a gauge in nanostrain
    altered[11] = np.random.default_rng(1).normal(0.0, 5.0, altered.shape[1])  # noise only
    result = estimate_f1(altered, RATE_HZ, start)
    assert result.reason is None
    assert result.f1_hz == pytest.approx(reference.f1_hz, abs=2 * reference.standard_error_hz)


def test_too_short_tail_is_rejected_with_its_reason():
    # 0.5 s of tail: about 2 cycles of 4.24 Hz, fewer than the 4 required.
    strain, start = passage_with_tail(4.2401, 18.0, 2, tail_s=0.5)
    result = estimate_f1(strain, RATE_HZ, start)
    assert result.f1_hz is None and result.standard_error_hz is None
    assert result.reason.startswith(REASON_TAIL_TOO_SHORT)
    assert "cycles" in result.reason
    # No tail at all: the record ends at the exit.
    none = estimate_f1(strain, RATE_HZ, strain.shape[1])
    assert none.f1_hz is None and none.reason.startswith(REASON_TAIL_TOO_SHORT)
    assert none.n_samples == 0
    # The same passage with its 2 s tail is accepted: the rejection is about the tail's length.
    strain, start = passage_with_tail(4.2401, 18.0, 2)
    assert estimate_f1(strain, RATE_HZ, start).reason is None


@pytest.mark.parametrize("n_sensors", [1, 15])
def test_pure_noise_is_rejected_as_too_noisy(n_sensors):
    # 300 seeds: with one channel, before the SNR took the fitted oscillation's mean out, 2 in
    # 300 fits wandered to 0.16 Hz and traded a huge slow oscillation against the offset (25 dB).
    snrs = []
    for seed in range(300):
        noise = np.random.default_rng(seed).normal(0.0, 1.0, (n_sensors, 2000))
        result = estimate_f1(noise, RATE_HZ, 0)
        assert result.f1_hz is None
        assert result.reason.startswith(REASON_TOO_NOISY), result.reason
        snrs.append(result.snr_db)
    # The fit finds about the largest periodogram ordinate of noise: 5-15 dB, below 20 dB.
    assert max(snrs) < 17.0


def test_weak_free_vibration_in_noise_is_rejected_and_a_stronger_one_is_not():
    t_s = np.arange(2000) / RATE_HZ
    ring = damped_cosine(t_s, 1.0, 0.8, 2 * math.pi * 4.24, 0.0)
    rng = np.random.default_rng(9)
    weak = estimate_f1(0.02 * ring + rng.normal(0.0, 1.0, t_s.size), RATE_HZ, 0)
    assert weak.f1_hz is None and weak.reason.startswith(REASON_TOO_NOISY)
    strong = estimate_f1(1.5 * ring + rng.normal(0.0, 1.0, t_s.size), RATE_HZ, 0)
    assert strong.reason is None and strong.snr_db > 20.0


def test_growing_oscillation_is_not_a_free_vibration():
    t_s = np.arange(2000) / RATE_HZ
    growing = damped_cosine(t_s, 1.0, -1.5, 2 * math.pi * 4.24, 0.0)  # zeta = -0.056
    result = estimate_f1(growing + np.random.default_rng(0).normal(0, 0.01, t_s.size), RATE_HZ, 0)
    assert result.f1_hz is None and result.reason.startswith(REASON_NOT_FREE_VIBRATION)


def test_invalid_inputs_raise():
    good = np.zeros((2, 3000))
    bad = good.copy()
    bad[1, 2500] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        estimate_f1(bad, RATE_HZ, 100)
    with pytest.raises(ValueError):
        estimate_f1(good, RATE_HZ, -1)
    with pytest.raises(ValueError):
        estimate_f1(good, 0.0, 0)
    with pytest.raises(ValueError):
        estimate_f1(good, RATE_HZ, 0, band_hz=(5.0, 2.0))
    with pytest.raises(ValueError):
        estimate_f1(np.zeros((2, 2, 10)), RATE_HZ, 0)


def test_exit_time_and_tail_start_by_hand():
    # 20 m + 12.3 m of axles at 16 m/s: 2.01875 s; plus 0.05 s margin at 1 kHz: sample 2068.75 -> 2069.
    assert exit_time_s(16.0, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M) == pytest.approx(2.01875, abs=1e-12)
    assert tail_start_index(1000.0, 16.0, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M) == 2069
    assert tail_start_index(1000.0, 16.0, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M, margin_s=0.0) == 2019
    # 20 m single axle at 10 m/s, 100 Hz, no margin: exactly 2 s, sample 200 (no float round-up).
    assert tail_start_index(100.0, 10.0, [], 20.0, margin_s=0.0) == 200
    with pytest.raises(ValueError):
        exit_time_s(0.0, [], 20.0)


@pytest.mark.parametrize("speed_m_s", [10.0, 16.0, 25.0])
def test_tail_found_from_the_static_estimate_lies_just_after_the_exit(speed_m_s):
    strain, _ = passage_with_tail(4.2401, speed_m_s, 4)
    exit_index = math.ceil(exit_time_s(speed_m_s, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M) * RATE_HZ)
    found = tail_start_from_static(strain, RATE_HZ, 4.24)
    # Never inside the crossing, at most about one filter span (235 samples) plus 0.1 s after it.
    assert exit_index <= found <= exit_index + 235 + 100
    # An unknown pre-trigger (0.7 s of noise before the entry) moves the found start with it.
    pre = np.random.default_rng(0).normal(0.0, 0.3, (strain.shape[0], 700)).astype(np.float32)
    shifted = tail_start_from_static(np.hstack((pre, strain)), RATE_HZ, 4.24)
    assert abs(shifted - (found + 700)) <= 5


def test_estimate_from_the_found_tail_agrees_with_the_layout_tail():
    strain, start = passage_with_tail(4.0179, 16.0, 8)
    by_layout = estimate_f1(strain, RATE_HZ, start)
    by_data = estimate_f1(strain, RATE_HZ, tail_start_from_static(strain, RATE_HZ, 4.24))
    assert by_data.reason is None
    assert by_data.f1_hz == pytest.approx(by_layout.f1_hz, abs=3 * by_layout.standard_error_hz)
    assert by_data.n_samples < by_layout.n_samples


def test_aggregate_is_the_inverse_variance_mean_for_consistent_estimates():
    values = np.array([4.239, 4.241, 4.240, 4.2405])
    errors = np.array([0.001, 0.002, 0.001, 0.004])
    weights = 1 / errors**2
    result = aggregate_f1(values, errors)
    assert result.f1_hz == pytest.approx(float(weights @ values / weights.sum()), rel=1e-12)
    # chi2 / (n - 1) is below 1 here, so the standard error is the internal one.
    chi2 = float(weights @ (values - result.f1_hz) ** 2)
    assert chi2 / 3 < 1
    assert result.standard_error_hz == pytest.approx(1 / math.sqrt(weights.sum()), rel=1e-12)
    assert (result.count, result.n_rejected) == (4, 0)


def test_aggregate_standard_error_follows_the_scatter_when_errors_understate_it():
    # 300 values with a true spread of 0.005 Hz but claimed errors of 0.001 Hz: the standard error
    # must be the spread's, sd / sqrt(n), not 0.001 / sqrt(n).
    rng = np.random.default_rng(2)
    values = 4.24 + rng.normal(0.0, 0.005, 300)
    result = aggregate_f1(values, np.full(300, 0.001))
    assert result.standard_error_hz == pytest.approx(0.005 / math.sqrt(300), rel=0.1)
    assert result.n_rejected == 0


def test_aggregate_rejects_outliers_and_drops_missing_estimates():
    rng = np.random.default_rng(4)
    values = list(4.24 + rng.normal(0.0, 0.004, 100)) + [3.5, 5.0, np.nan, None]
    errors = [0.004] * 102 + [np.nan, None]
    result = aggregate_f1(values, errors)
    assert (result.count, result.n_rejected) == (100, 2)
    assert result.f1_hz == pytest.approx(4.24, abs=4 * 0.004 / 10)
    empty = aggregate_f1([np.nan], [0.01])
    assert (empty.f1_hz, empty.standard_error_hz, empty.count) == (None, None, 0)
    single = aggregate_f1([4.2], [0.01])
    assert (single.f1_hz, single.standard_error_hz, single.count) == (4.2, 0.01, 1)
    with pytest.raises(ValueError):
        aggregate_f1([4.2, 4.3], [0.01])


def test_docstring_examples_run():
    failures, tried = doctest.testmod(f1_module, raise_on_error=False)
    assert tried >= 8 and failures == 0
