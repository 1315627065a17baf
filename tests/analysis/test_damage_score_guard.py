"""The damage score's guard against a baseline's own sampling error (`app.analysis.damage_score`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.analysis.damage_score import (
    _baseline_cells,
    _baseline_error_ratios,
    calibrate_score,
    damage_scores,
    q_upper_tail,
)


def test_baseline_error_ratio_matches_the_closed_form_for_one_normal_cell() -> None:
    """One cell of n normal passages, windows of n_w: ``ratio = (s**2/n_w + d**2) / (s*^2 (1/n_w +
    1/n))`` with ``d`` the bootstrap mean's shift, so ``var(log ratio) = 2/n`` (a normal sample
    variance's bootstrap error) ``+ 2 r**2`` (``d**2 = s**2 chi2_1 / n``, ``r = (1/n) / (1/n_w +
    1/n)``), and its mean is 1 to within ``2/n``."""
    n, n_w = 4000, 50
    rng = np.random.default_rng(3)
    daf = rng.normal(1.1, 0.03, (n, 1))
    cells = _baseline_cells(daf, np.zeros(n, dtype=np.int64))
    ratios = _baseline_error_ratios(cells, n_w, 2000, np.random.default_rng(4), 1, 3)
    r = (1.0 / n) / (1.0 / n_w + 1.0 / n)
    assert np.log(ratios).std() == pytest.approx(np.sqrt(2.0 / n + 2.0 * r**2), rel=0.1)
    assert ratios.mean() == pytest.approx(1.0, abs=0.003)


def _correlated_baseline(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Six sensors that move together (one truck excites them all), eight speed bins."""
    rng = np.random.default_rng(seed)
    bins = rng.integers(0, 8, n)
    shared = rng.normal(0.0, 0.02, (n, 1))
    daf = 1.1 + 0.01 * bins[:, None] + shared + rng.normal(0.0, 0.01, (n, 6))
    return daf, bins


def test_the_guard_is_at_least_one_and_off_without_a_confidence() -> None:
    daf, bins = _correlated_baseline(3000, 1)
    guarded = calibrate_score(daf, bins, 100, n_pseudo_windows=400, seed=2)
    plain = calibrate_score(daf, bins, 100, n_pseudo_windows=400, seed=2, guard_confidence=None)
    assert plain.tail_guard == 1.0
    assert 1.0 < guarded.tail_guard < 1.2
    # The guard changes nothing else: same draws, same cumulants.
    assert replace(guarded, tail_guard=1.0) == plain
    # A higher confidence asks for more.
    stricter = calibrate_score(daf, bins, 100, n_pseudo_windows=400, seed=2, guard_confidence=0.99)
    assert stricter.tail_guard > guarded.tail_guard


def test_a_guarded_score_reads_q_divided_by_the_guard() -> None:
    daf, bins = _correlated_baseline(3000, 5)
    calibration = calibrate_score(daf, bins, 100, n_pseudo_windows=400, seed=6)
    unguarded = replace(calibration, tail_guard=1.0)
    q = np.array([50.0, 80.0, 120.0])
    assert q_upper_tail(q, 48, calibration) == pytest.approx(
        q_upper_tail(q / calibration.tail_guard, 48, unguarded), rel=1e-12
    )
    window = daf[:100]
    count = np.stack([np.bincount(bins[:100], minlength=8)] * 6)[None].astype(float)
    mean = np.stack([np.bincount(bins[:100], weights=window[:, s], minlength=8) for s in range(6)])[
        None
    ] / np.maximum(count, 1)
    b_count = np.stack([np.bincount(bins, minlength=8)] * 6).astype(float)
    b_mean = np.stack([np.bincount(bins, weights=daf[:, s], minlength=8) for s in range(6)]) / b_count
    sd = np.full(6, 0.022)
    groups = ["g"] * 6
    with_guard = damage_scores(count, mean, b_count, b_mean, sd, groups, calibration)
    without = damage_scores(count, mean, b_count, b_mean, sd, groups, unguarded)
    assert with_guard.q == pytest.approx(without.q)  # Q itself is reported as measured
    assert with_guard.score[0] < without.score[0]
    assert with_guard.p_value[0] == pytest.approx(
        q_upper_tail(without.q / calibration.tail_guard, without.n_cells, unguarded)[0], rel=1e-9
    )
