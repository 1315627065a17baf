"""The damage score with each cell standardised by its own baseline sd (``per_cell_sd``).

Checked against Student's t computed independently (scipy.stats), and against what the option is
for: when the DAF's scatter differs between cells, the sensor's pooled sd makes z**2 too large in
the noisy cells and too small in the quiet ones, so a window that happens to fall in noisy cells
(a summer window in a spring baseline's warmest temperature bins) scores high on a healthy
bridge; the cell's own sd, read through Student's t, gives z**2 a mean of 1 in every cell.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.analysis.damage_score import (
    ScoreCalibration,
    calibrate_score,
    damage_score,
    damage_scores,
    pooled_residual_sd,
)


def test_one_cell_is_students_t_mapped_to_the_normal() -> None:
    n_b, n_w, sd_b, diff = 4, 2, 0.02, 0.05
    calibration = ScoreCalibration(1.0, 1.0, 2000, 2, third_cumulant=1.0, per_cell_sd=True)
    overall, _ = damage_score([[n_w]], [[1.1 + diff]], [[n_b]], [[1.1]], [[sd_b]], ["A"], calibration)
    t = diff / (sd_b * np.sqrt(1 / n_w + 1 / n_b))
    z = stats.norm.isf(stats.t.sf(t, df=n_b - 1))
    assert overall.q == pytest.approx(z**2, rel=1e-10)
    assert overall.n_cells == 1


def test_far_tail_keeps_its_precision() -> None:
    # t on 3 dof of about 1e3, 1e4 and 1e5: the largest's tail probability is below float64's
    # resolution of 1 - cdf (cdf rounds to 1, z to infinity); the lower tail of -|t| keeps all
    # three finite and in order.
    calibration = ScoreCalibration(1.0, 1.0, 2000, 2, third_cumulant=1.0, per_cell_sd=True)
    qs = []
    for diff in (1.0, 10.0, 100.0):
        overall, _ = damage_score([[2]], [[1.0 + diff]], [[4]], [[1.0]], [[0.001]], ["A"], calibration)
        qs.append(overall.q)
    assert np.all(np.isfinite(qs)) and qs[0] < qs[1] < qs[2]


def _heteroscedastic_cells(
    rng: np.random.Generator, n_cells: int, n_b: int, n_w: int, n_windows: int
) -> tuple[np.ndarray, ...]:
    """Healthy normal cells whose sd is 0.01 in the first half and 0.03 in the second."""
    sd = np.where(np.arange(n_cells) < n_cells // 2, 0.01, 0.03)[None, :]
    base = 1.05 + sd * rng.normal(size=(n_b, n_cells))
    windows = 1.05 + sd[None] * rng.normal(size=(n_windows, n_w, n_cells))
    b_count = np.full((1, n_cells), float(n_b))
    b_mean = base.mean(axis=0)[None, :]
    b_sd = base.std(axis=0, ddof=1)[None, :]
    w_count = np.full((n_windows, 1, n_cells), float(n_w))
    w_mean = windows.mean(axis=1)[:, None, :]
    return b_count, b_mean, b_sd, w_count, w_mean


@pytest.mark.parametrize("per_cell_sd", [False, True])
def test_mean_z2_per_cell_with_unequal_scatter(per_cell_sd: bool) -> None:
    rng = np.random.default_rng(3)
    n_cells, n_windows = 40, 3000
    z2_quiet, z2_noisy = [], []
    for _ in range(20):  # fresh baselines: the claim is about z**2 averaged over baselines
        b_count, b_mean, b_sd, w_count, w_mean = _heteroscedastic_cells(rng, n_cells, 8, 3, n_windows // 20)
        sd = b_sd if per_cell_sd else pooled_residual_sd(b_count, b_sd)
        calibration = ScoreCalibration(1.0, 1.0, 2000, 3, third_cumulant=1.0, per_cell_sd=per_cell_sd)
        for half, out in ((slice(0, n_cells // 2), z2_quiet), (slice(n_cells // 2, n_cells), z2_noisy)):
            s = damage_scores(
                w_count[:, :, half],
                w_mean[:, :, half],
                b_count[:, half],
                b_mean[:, half],
                sd[:, half] if per_cell_sd else sd,
                ["A"],
                calibration,
            )
            out.append(s.q / s.n_cells)
    quiet, noisy = np.concatenate(z2_quiet).mean(), np.concatenate(z2_noisy).mean()
    if per_cell_sd:
        assert quiet == pytest.approx(1.0, abs=0.05) and noisy == pytest.approx(1.0, abs=0.05)
    else:  # the pooled variance is 5e-4 against 1e-4 and 9e-4: z**2 about 0.2 and 1.8
        assert quiet < 0.4 and noisy > 1.5


def test_calibration_records_its_standardisation_and_scores_refuse_a_mismatch() -> None:
    rng = np.random.default_rng(5)
    bins = rng.integers(0, 6, size=400)
    daf = 1.05 + 0.01 * (1 + bins[:, None] % 3) * rng.normal(size=(400, 2))
    calibration = calibrate_score(daf, bins, 40, n_pseudo_windows=300, seed=1, per_cell_sd=True)
    assert calibration.per_cell_sd and calibration.calibrated
    assert calibration.mean_z2 == pytest.approx(1.0, abs=0.1)
    pooled = calibrate_score(daf, bins, 40, n_pseudo_windows=300, seed=1)
    with pytest.raises(ValueError, match="one sd per sensor"):
        damage_score(
            np.ones((2, 6)),
            np.ones((2, 6)),
            np.ones((2, 6)),
            np.ones((2, 6)),
            np.full((2, 6), 0.01),
            ["A", "A"],
            pooled,
        )
    with pytest.raises(ValueError, match="per-cell calibration"):
        damage_score(
            np.ones((2, 6)),
            np.ones((2, 6)),
            np.ones((2, 6)),
            np.ones((2, 6)),
            [0.01, 0.01],
            ["A", "A"],
            calibration,
        )
