"""The calibrated damage score: its healthy distribution, its calibration, the DI noise floor.

Checked against what the statistic claims, on simulated passages whose truth is known: healthy
scores are N(0, 1) whatever the traffic volume, the calibration holds the false-alarm rate when
sensors are correlated (the independent-cells model does not), and the noise floor is the mean
healthy DI of equation (10) computed by the project's own DI code.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.analysis.damage_index import damage_index
from app.analysis.damage_score import (
    MAX_SCORE,
    UNCALIBRATED,
    ScoreCalibration,
    calibrate_score,
    damage_score,
    damage_scores,
    di_noise_floor_percent,
    di_noise_floor_percents,
    false_alarm_probability,
    pooled_residual_sd,
    q_upper_tail,
    score_threshold,
)

N_SENSORS = 6
N_BINS = 12
GROUPS = ["A", "A", "B", "B", "C", "C"]
SIGMA = 0.03
HEALTHY_MEAN = 1.05 + 0.02 * np.sin(np.linspace(0, 3, N_BINS))[None, :] + 0.01 * np.arange(N_SENSORS)[:, None]


def passages(
    rng: np.random.Generator, n: int, correlation: float = 0.0, shift: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """n passages: their bins (uniform) and DAF per sensor, with a shared per-passage factor."""
    bins = rng.integers(0, N_BINS, size=n)
    mean = HEALTHY_MEAN if shift is None else HEALTHY_MEAN + shift
    shared = rng.normal(size=(n, 1))
    own = rng.normal(size=(n, N_SENSORS))
    noise = SIGMA * (np.sqrt(correlation) * shared + np.sqrt(1.0 - correlation) * own)
    return bins, mean[:, bins].T + noise


def cells(bins: np.ndarray, daf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    count = np.zeros((N_SENSORS, N_BINS))
    total = np.zeros((N_SENSORS, N_BINS))
    total_sq = np.zeros((N_SENSORS, N_BINS))
    for s in range(N_SENSORS):
        count[s] = np.bincount(bins, minlength=N_BINS)
        total[s] = np.bincount(bins, weights=daf[:, s], minlength=N_BINS)
        total_sq[s] = np.bincount(bins, weights=daf[:, s] ** 2, minlength=N_BINS)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / count
        std = np.sqrt(np.maximum((total_sq - total * mean) / (count - 1), 0.0))
    return count, mean, std


def window_scores(
    rng: np.random.Generator,
    baseline: tuple[np.ndarray, np.ndarray],
    n_windows: int,
    passages_per_window: int,
    correlation: float,
    calibration=UNCALIBRATED,
    shift: np.ndarray | None = None,
) -> np.ndarray:
    b_count, b_mean, b_std = cells(*baseline)
    sd = pooled_residual_sd(b_count, b_std)
    scores = []
    for _ in range(n_windows):
        w_count, w_mean, _ = cells(*passages(rng, passages_per_window, correlation, shift))
        overall, _ = damage_score(w_count, w_mean, b_count, b_mean, sd, GROUPS, calibration)
        scores.append(overall.score)
    return np.array(scores)


@pytest.mark.parametrize("passages_per_window", [40, 400])
def test_healthy_scores_are_standard_normal_whatever_the_traffic_volume(passages_per_window: int) -> None:
    rng = np.random.default_rng(1)
    baseline = passages(rng, 6000)
    scores = window_scores(rng, baseline, 400, passages_per_window, correlation=0.0)
    # 400 draws: the mean's standard error is 0.05, the sd's about 0.035.
    assert abs(scores.mean()) < 0.2
    assert 0.85 < scores.std() < 1.15


def test_the_di_floor_moves_with_traffic_volume_where_the_score_does_not() -> None:
    rng = np.random.default_rng(2)
    baseline = passages(rng, 6000)
    b_count, b_mean, _ = cells(*baseline)
    floors = []
    for n in (40, 400):
        w_count, w_mean, _ = cells(*passages(rng, n))
        floors.append(
            damage_index(w_mean, w_count, b_mean, b_count, GROUPS, min_passages_per_bin=1).di_percent
        )
    assert floors[0] > 2.0 * floors[1]  # about sqrt(10) apart: the DI's healthy level is not fixed


def test_noise_floor_equals_the_mean_healthy_di_of_equation_10() -> None:
    rng = np.random.default_rng(3)
    baseline = passages(rng, 20_000)
    b_count, b_mean, b_std = cells(*baseline)
    sd = pooled_residual_sd(b_count, b_std)
    dis, floors = [], []
    for _ in range(300):
        w_count, w_mean, _ = cells(*passages(rng, 120))
        di = damage_index(w_mean, w_count, b_mean, b_count, GROUPS, min_passages_per_bin=3)
        used = (w_count >= 3) & (b_count >= 3) & (np.abs(b_mean - 1.0) >= 0.01)
        dis.append(di.di_percent)
        floors.append(di_noise_floor_percent(w_count, b_count, b_mean, sd, used))
    # The floor is an expectation: the mean DI over healthy windows matches it within 3 %.
    assert np.mean(dis) == pytest.approx(np.mean(floors), rel=0.03)


def test_correlated_sensors_break_the_independent_model_and_the_calibration_restores_the_rate() -> None:
    rng = np.random.default_rng(4)
    baseline = passages(rng, 6000, correlation=0.7)
    alpha = 0.05
    threshold = score_threshold(alpha)
    uncalibrated = window_scores(rng, baseline, 400, 150, correlation=0.7)
    calibration = calibrate_score(baseline[1], baseline[0], 150, n_pseudo_windows=400, seed=5)
    calibrated = window_scores(rng, baseline, 400, 150, correlation=0.7, calibration=calibration)
    assert calibration.calibrated and calibration.dispersion > 1.5  # correlation seen and measured
    assert (uncalibrated > threshold).mean() > 2.5 * alpha
    # 400 windows at alpha = 0.05: 20 expected false alarms, sd 4.4.
    assert 0.02 < (calibrated > threshold).mean() < 0.09


def _equicorrelated_cumulants(correlation: float, n_sensors: int) -> tuple[float, float]:
    """Dispersion and third cumulant per cell of Q when a bin's n_sensors z-scores have one
    common correlation: eigenvalues 1 + (n - 1) rho (once) and 1 - rho; tr(C**r) / n."""
    eig = np.array([1.0 + (n_sensors - 1) * correlation] + [1.0 - correlation] * (n_sensors - 1))
    return float((eig**2).mean()), float((eig**3).mean())


def test_three_cumulants_give_the_far_tail_of_correlated_cells_where_two_do_not() -> None:
    # Q of 20 bins of 15 equicorrelated standard normal z-scores (15 gauges, as the paper's
    # plate) is exactly 9.4 chi2(20) + 0.4 chi2(280); its tail is drawn directly (numpy's
    # chi-square generator, not the incomplete gamma function the score uses) and compared at the
    # one-a-year level.
    rho, n_sensors, n_bins = 0.6, 15, 20
    eig_big, eig_small = 1.0 + (n_sensors - 1) * rho, 1.0 - rho
    rng = np.random.default_rng(11)
    q = eig_big * rng.chisquare(n_bins, 2_000_000) + eig_small * rng.chisquare(
        n_bins * (n_sensors - 1), 2_000_000
    )
    alpha = 1.0 / 365.25
    q_alpha = np.quantile(q, 1.0 - alpha)  # 5,476 draws above it: its own error is about 1.4 %
    dispersion, third = _equicorrelated_cumulants(rho, n_sensors)
    k = n_sensors * n_bins
    three = ScoreCalibration(1.0, dispersion, 2000, 100, third_cumulant=third)
    two = ScoreCalibration(1.0, dispersion, 2000, 100)
    assert float(q_upper_tail(q_alpha, k, three)) == pytest.approx(alpha, rel=0.1)
    assert float(q_upper_tail(q_alpha, k, two)) < 0.7 * alpha  # too light a tail: over-alarms (0.58)


def test_with_the_two_moment_third_cumulant_the_reading_is_the_two_moment_one() -> None:
    # The scaled chi-square a chi2(nu) has k3 = 2 k2**2 / k1; given that k3, c = 0 and a, nu agree.
    two = ScoreCalibration(1.2, 3.0, 2000, 100)
    implied = ScoreCalibration(1.2, 3.0, 2000, 100, third_cumulant=3.0**2 / 1.2)
    q = np.array([50.0, 150.0, 400.0])
    assert q_upper_tail(q, 100, implied) == pytest.approx(q_upper_tail(q, 100, two), rel=1e-9)


def test_a_low_q_reads_as_healthy_not_as_minus_infinity() -> None:
    # With a large third cumulant the fitted shift c = k1 - 2 k2**2 / k3 is 77.5 here: the
    # three-cumulant reading alone would give p = 1 (score -inf) to any Q below it.
    calibration = ScoreCalibration(1.0, 3.0, 2000, 100, third_cumulant=40.0)
    q = np.linspace(0.0, 400.0, 4001)
    p = q_upper_tail(q, 100, calibration)
    assert np.all(np.diff(p) <= 0.0) and np.all(p[q >= 40.0] < 1.0)
    below, above = q_upper_tail(np.array([100.0 - 1e-9, 100.0]), 100, calibration)
    assert below == pytest.approx(above, abs=1e-9)  # joined at the mean
    # A window with Q = 70 (1.2 sd below the mean, under c) scores about -1.2, not -MAX_SCORE.
    low = damage_scores(
        np.ones((1, 1, 100)),
        np.full((1, 1, 100), np.sqrt(0.7)),
        np.full((1, 100), 1e12),
        np.zeros((1, 100)),
        [1.0],
        ["A"],
        calibration,
    )
    assert low.q[0] == pytest.approx(70.0) and -2.0 < low.score[0] < -0.5


def test_calibration_measures_the_cumulants_of_correlated_sensors() -> None:
    rng = np.random.default_rng(12)
    baseline = passages(rng, 6000, correlation=0.7)
    calibration = calibrate_score(baseline[1], baseline[0], 150, n_pseudo_windows=2000, seed=13)
    dispersion, third = _equicorrelated_cumulants(0.7, N_SENSORS)  # 3.45 and 15.2 (3.45**2 = 11.9)
    assert calibration.mean_z2 == pytest.approx(1.0, rel=0.03)
    # 2000 pseudo-windows: the variance to about 4 %, the third cumulant to about 12 %.
    assert calibration.dispersion == pytest.approx(dispersion, rel=0.12)
    assert calibration.third_cumulant == pytest.approx(third, rel=0.3)


def test_a_shift_at_some_speeds_up_and_others_down_is_detected() -> None:
    rng = np.random.default_rng(6)
    baseline = passages(rng, 6000)
    calibration = calibrate_score(baseline[1], baseline[0], 300, n_pseudo_windows=300, seed=7)
    shift = np.zeros((N_SENSORS, N_BINS))
    shift[:, : N_BINS // 2] = +0.01  # a third of the DAF scatter, each way
    shift[:, N_BINS // 2 :] = -0.01
    damaged = window_scores(rng, baseline, 50, 300, 0.0, calibration, shift)
    assert (damaged > score_threshold(false_alarm_probability(86_400.0))).mean() > 0.9


def test_no_cells_gives_no_score() -> None:
    empty = np.zeros((N_SENSORS, N_BINS))
    overall, by_group = damage_score(empty, empty * np.nan, empty, empty * np.nan, np.ones(N_SENSORS), GROUPS)
    assert overall.score is None and overall.n_cells == 0 and by_group["A"].score is None


def test_too_small_a_baseline_stays_uncalibrated() -> None:
    rng = np.random.default_rng(8)
    bins, daf = passages(rng, 100)
    assert calibrate_score(daf, bins, 80) == UNCALIBRATED


def test_the_many_window_score_and_floor_equal_the_one_window_functions() -> None:
    # A year's activation scores every window in one pass; each window must get exactly what
    # the one-window functions (checked above against the chi-square and eq. (10)) give it.
    rng = np.random.default_rng(7)
    n_windows, n_sensors, n_bins = 12, 5, 9
    groups = ["A", "A", "B", "B", "C"]
    b_count = rng.integers(0, 8, size=(n_sensors, n_bins)).astype(float)
    b_mean = np.where(b_count > 0, 1.1 + rng.normal(0, 0.03, (n_sensors, n_bins)), np.nan)
    b_std = np.where(b_count > 1, 0.02, np.nan)
    residual_sd = pooled_residual_sd(b_count, b_std)
    w_count = rng.integers(0, 4, size=(n_windows, n_sensors, n_bins)).astype(float)
    w_count[3] = 0.0  # a window without passages
    w_count[5, 4] = 0.0  # group C empty in one window
    w_mean = np.where(w_count > 0, 1.1 + rng.normal(0, 0.03, w_count.shape), np.nan)
    w_mean[7] = np.where(w_count[7] > 0, b_mean, np.nan)  # identical to its baseline: Q = 0
    used = (w_count >= 2) & (b_count >= 3)
    calibration = ScoreCalibration(mean_z2=1.3, dispersion=2.1, n_pseudo_windows=500, passages_per_window=40)

    many = damage_scores(w_count, w_mean, b_count, b_mean, residual_sd, groups, calibration)
    floors = di_noise_floor_percents(w_count, b_count, b_mean, residual_sd, used)
    assert many.groups == ("A", "B", "C")
    for k in range(n_windows):
        overall, by_group = damage_score(
            w_count[k], w_mean[k], b_count, b_mean, residual_sd, groups, calibration
        )
        assert many.n_cells[k] == overall.n_cells
        assert many.q[k] == pytest.approx(overall.q, rel=1e-12, abs=1e-12)
        if overall.score is None:
            assert np.isnan(many.score[k]) and np.isnan(many.p_value[k])
        else:
            assert many.p_value[k] == pytest.approx(overall.p_value, rel=1e-12)
            assert many.score[k] == pytest.approx(max(-MAX_SCORE, overall.score), rel=1e-12)
        for g, one in by_group.items():
            column = many.groups.index(g)
            assert many.n_cells_by_group[k, column] == one.n_cells
            if one.score is None:
                assert np.isnan(many.score_by_group[k, column])
            else:
                assert many.score_by_group[k, column] == pytest.approx(max(-MAX_SCORE, one.score), rel=1e-12)
        floor = di_noise_floor_percent(w_count[k], b_count, b_mean, residual_sd, used[k])
        assert np.isnan(floors[k]) if floor is None else floors[k] == pytest.approx(floor, rel=1e-12)
    assert np.isnan(many.score[3]) and many.score[7] == -MAX_SCORE
