"""Equation (10) on small matrices worked by hand, the exclusion rules, and the accumulator helper."""

import math

import numpy as np
import pytest

from app.analysis.damage_index import (
    EXCLUSION_REASONS,
    bin_columns,
    damage_index,
    damage_index_from_cells,
    damage_index_from_sums,
    damage_index_windows,
    mean_and_std_from_sums,
)

NAN = float("nan")

# Two sensors x three bins, min_passages_per_bin = 3, min_dynamic_increment = 0.01.
#
#            baseline mean / count        window mean / count
#   A1  b0   1.10 / 5                      1.12 / 4   used: |1.12 - 1.10| / 0.10 = 0.2
#   A1  b1   1.20 / 5                      1.14 / 3   used: |1.14 - 1.20| / 0.20 = 0.3
#   A1  b2   1.005 / 5                     1.30 / 6   baseline_near_one (|0.005| < 0.01)
#   B1  b0   0.95 / 5                      0.93 / 3   used: |0.93 - 0.95| / |0.95 - 1| = 0.4
#   B1  b1   0.90 / 2                      0.85 / 3   baseline_thin (2 < 3)
#   B1  b2   1.25 / 5                      --   / 0   window_missing
#
#   A1 = (0.2 + 0.3) / 2 = 0.25 -> 25 %;  B1 = 0.4 -> 40 %;  DI = (0.25 + 0.4) / 2 -> 32.5 %
#   cells used 3, bins used {0, 1} -> 2, baseline cells passing the baseline rules:
#   A1 b0, A1 b1, B1 b0, B1 b2 -> 4, coverage 3 / 4 = 0.75.
BASELINE_MEAN = [[1.10, 1.20, 1.005], [0.95, 0.90, 1.25]]
BASELINE_COUNT = [[5, 5, 5], [5, 2, 5]]
WINDOW_MEAN = [[1.12, 1.14, 1.30], [0.93, 0.85, NAN]]
WINDOW_COUNT = [[4, 3, 6], [3, 3, 0]]


def hand_example():
    return damage_index(
        WINDOW_MEAN,
        WINDOW_COUNT,
        BASELINE_MEAN,
        BASELINE_COUNT,
        ["A", "B"],
        ["A1", "B1"],
        min_passages_per_bin=3,
        min_dynamic_increment=0.01,
    )


def test_hand_worked_example():
    di = hand_example()
    assert di.di_percent == pytest.approx(32.5, abs=1e-9)
    assert di.di_by_sensor_percent == pytest.approx({"A1": 25.0, "B1": 40.0}, abs=1e-9)
    assert di.di_by_group_percent == pytest.approx({"A": 25.0, "B": 40.0}, abs=1e-9)
    assert (di.n_cells_used, di.n_bins, di.n_sensors_used, di.n_baseline_cells) == (3, 2, 2, 4)
    assert di.coverage == pytest.approx(0.75)
    assert di.excluded == {
        "baseline_missing": 0,
        "baseline_thin": 1,
        "baseline_non_finite": 0,
        "baseline_near_one": 1,
        "window_missing": 1,
        "window_thin": 0,
        "window_non_finite": 0,
    }


def test_result_is_frozen():
    with pytest.raises(AttributeError):
        hand_example().di_percent = 0.0  # type: ignore[misc]


def test_each_exclusion_rule_and_its_order():
    # One sensor, bins 0..8; each of bins 0..6 fails exactly the rule named, bin 7 is empty on
    # both sides (not counted anywhere), bin 8 is used: |1.26 - 1.20| / 0.20 = 0.3 -> DI 30 %.
    # Baseline cells passing the baseline rules: bins 4, 5, 6, 8 -> coverage 1 / 4.
    b_mean = [[1.2, 1.2, NAN, 1.005, 1.2, 1.2, 1.2, NAN, 1.2]]
    b_count = [[0, 2, 5, 5, 5, 5, 5, 0, 5]]
    w_mean = [[1.3, 1.3, 1.3, 1.3, NAN, 1.3, NAN, NAN, 1.26]]
    w_count = [[5, 5, 5, 5, 0, 1, 5, 0, 5]]
    di = damage_index(w_mean, w_count, b_mean, b_count, ["C"], ["C1"], min_passages_per_bin=3)
    assert di.excluded == dict.fromkeys(EXCLUSION_REASONS, 1)
    assert di.di_percent == pytest.approx(30.0, abs=1e-9)
    assert di.n_cells_used == 1 and di.n_baseline_cells == 4
    assert di.coverage == pytest.approx(0.25)


def test_thin_baseline_wins_over_a_missing_window():
    # A cell failing several rules is counted once, under the first in the stated order.
    di = damage_index([[NAN]], [[0]], [[1.2]], [[1]], ["A"], min_passages_per_bin=3)
    assert di.excluded["baseline_thin"] == 1 and sum(di.excluded.values()) == 1


def test_equal_bins_reduce_to_equation_10_literally():
    rng = np.random.default_rng(11)
    n, m = 15, 20
    b = 1.0 + rng.uniform(0.02, 0.3, (n, m)) * rng.choice([-1, 1], (n, m))
    w = b + rng.normal(0, 0.02, (n, m))
    counts = np.full((n, m), 10)
    groups = ["A"] * 5 + ["B"] * 5 + ["C"] * 5
    di = damage_index(w, counts, b, counts, groups, min_passages_per_bin=3)
    # Equation (10) written out with loops.
    outer = 0.0
    for i in range(n):
        inner = 0.0
        for j in range(m):
            inner += abs((w[i, j] - b[i, j]) / (b[i, j] - 1.0))
        outer += inner / m
    assert di.di_percent == pytest.approx(outer / n * 100.0, rel=1e-12)
    group_b = (
        sum(sum(abs((w[i, j] - b[i, j]) / (b[i, j] - 1.0)) for j in range(m)) / m for i in range(5, 10)) / 5
    )
    assert di.di_by_group_percent["B"] == pytest.approx(group_b * 100.0, rel=1e-12)
    assert di.coverage == 1.0 and di.n_bins == m


def test_identical_window_and_baseline_give_zero():
    b = [[1.1, 1.2], [0.9, 1.3]]
    di = damage_index(b, [[4, 4], [4, 4]], b, [[4, 4], [4, 4]], ["A", "B"])
    assert di.di_percent == 0.0


def test_nothing_usable_gives_none_and_zero_coverage():
    di = damage_index([[NAN]], [[0]], [[NAN]], [[0]], ["A"], ["A1"])
    assert di.di_percent is None
    assert di.di_by_group_percent == {"A": None}
    assert di.di_by_sensor_percent == {"A1": None}
    assert di.coverage == 0.0 and di.n_bins == 0
    assert sum(di.excluded.values()) == 0


def test_group_without_used_cells_is_none_but_present():
    di = damage_index([[1.3], [1.3]], [[5], [0]], [[1.2], [1.2]], [[5], [5]], ["A", "B"])
    assert di.di_by_group_percent["A"] == pytest.approx(50.0)
    assert di.di_by_group_percent["B"] is None
    assert di.di_percent == pytest.approx(50.0)


def test_from_sparse_cells_matches_the_dense_hand_example():
    codes, bins = ["A1", "B1"], [10, 11, 12]
    window = {
        (codes[i], bins[j]): (WINDOW_MEAN[i][j], WINDOW_COUNT[i][j])
        for i in range(2)
        for j in range(3)
        if WINDOW_COUNT[i][j] > 0
    }
    baseline = {
        (codes[i], bins[j]): (BASELINE_MEAN[i][j], BASELINE_COUNT[i][j]) for i in range(2) for j in range(3)
    }
    di = damage_index_from_cells(window, baseline, {"A1": "A", "B1": "B"}, min_passages_per_bin=3)
    assert di == hand_example()


def test_from_cells_rejects_unknown_sensors():
    with pytest.raises(ValueError):
        damage_index_from_cells({("Z9", 1): (1.2, 5)}, {}, {"A1": "A"})


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError):
        damage_index([[1.1, 1.2]], [[3]], [[1.1, 1.2]], [[3, 3]], ["A"])


def test_mean_and_std_from_sums_matches_numpy():
    rng = np.random.default_rng(5)
    groups = [rng.normal(1.05, 10 ** rng.uniform(-4, -1), size=rng.integers(2, 2000)) for _ in range(50)]
    count = np.array([len(g) for g in groups])
    total = np.array([g.sum() for g in groups])
    total_sq = np.array([(g**2).sum() for g in groups])
    mean, std = mean_and_std_from_sums(count, total, total_sq)
    np.testing.assert_allclose(mean, [g.mean() for g in groups], rtol=1e-12)
    np.testing.assert_allclose(std, [g.std(ddof=1) for g in groups], rtol=1e-5)


def test_mean_and_std_edge_counts():
    mean, std = mean_and_std_from_sums([0, 1, 3], [0.0, 1.2, 3.3], [0.0, 1.44, 3.63])
    assert math.isnan(mean[0]) and math.isnan(std[0])
    assert mean[1] == pytest.approx(1.2) and std[1] == 0.0
    # three equal values 1.1: rounding may push the variance a hair below zero; clipped to 0
    assert mean[2] == pytest.approx(1.1) and std[2] == pytest.approx(0.0, abs=1e-7)
    with pytest.raises(ValueError):
        mean_and_std_from_sums([-1], [0.0], [0.0])


# --- many windows at once ---------------------------------------------------------------


def reference_di(w_mean, w_count, b_mean, b_count, groups, min_n, min_inc):
    """The module docstring's rules written out cell by cell, for one window (an independent path)."""
    n_sensors, n_bins = len(b_mean), len(b_mean[0])
    excluded = dict.fromkeys(EXCLUSION_REASONS, 0)
    used = [[False] * n_bins for _ in range(n_sensors)]
    baseline_ok = 0
    for i in range(n_sensors):
        for j in range(n_bins):
            bm, bn, wm, wn = b_mean[i][j], b_count[i][j], w_mean[i][j], w_count[i][j]
            inc = abs(bm - 1.0) if math.isfinite(bm) else float("nan")
            rules = [
                ("baseline_missing", bn <= 0),
                ("baseline_thin", bn < min_n),
                ("baseline_non_finite", not math.isfinite(bm)),
                ("baseline_near_one", not (inc >= min_inc and inc > 0)),
            ]
            if not any(failed for _, failed in rules):
                baseline_ok += 1
            rules += [
                ("window_missing", wn <= 0),
                ("window_thin", wn < min_n),
                ("window_non_finite", not math.isfinite(wm)),
            ]
            if wn <= 0 and bn <= 0:
                continue
            failing = [reason for reason, failed in rules if failed]
            if failing:
                excluded[failing[0]] += 1
            else:
                used[i][j] = True
    per_sensor = {}
    for i in range(n_sensors):
        terms = [
            abs(w_mean[i][j] - b_mean[i][j]) / abs(b_mean[i][j] - 1.0) for j in range(n_bins) if used[i][j]
        ]
        if terms:
            per_sensor[i] = sum(terms) / len(terms)

    def mean(rows):
        values = [per_sensor[i] * 100 for i in rows if i in per_sensor]
        return sum(values) / len(values) if values else None

    n_used = sum(map(sum, used))
    return {
        "di": mean(range(n_sensors)),
        "groups": {g: mean([i for i in range(n_sensors) if groups[i] == g]) for g in dict.fromkeys(groups)},
        "n_cells": n_used,
        "n_bins": sum(any(used[i][j] for i in range(n_sensors)) for j in range(n_bins)),
        "coverage": n_used / baseline_ok if baseline_ok else 0.0,
        "excluded": excluded,
    }


def random_case(rng, n_windows, n_sensors, n_bins):
    b_mean = 1.0 + rng.choice([-1, 1], (n_sensors, n_bins)) * rng.choice(
        [0.0, 0.005, 0.05, 0.2], (n_sensors, n_bins)
    )
    b_mean[rng.random((n_sensors, n_bins)) < 0.05] = NAN
    b_count = rng.integers(0, 6, (n_sensors, n_bins))
    w_mean = b_mean + rng.normal(0, 0.03, (n_windows, n_sensors, n_bins))
    w_mean[rng.random(w_mean.shape) < 0.05] = NAN
    w_count = rng.integers(0, 6, (n_windows, n_sensors, n_bins))
    return w_mean, w_count, b_mean, b_count


def test_many_windows_match_the_rules_written_out_cell_by_cell():
    rng = np.random.default_rng(21)
    groups = ["A", "A", "B", "C", "C"]
    w_mean, w_count, b_mean, b_count = random_case(rng, 40, len(groups), 7)
    result = damage_index_windows(w_mean, w_count, b_mean, b_count, groups, min_passages_per_bin=3)
    checked_used = 0
    for k in range(len(w_mean)):
        expected = reference_di(w_mean[k], w_count[k], b_mean, b_count, groups, 3, 0.01)
        got = result.window(k, [str(i) for i in range(len(groups))])
        assert got.excluded == expected["excluded"]
        assert got.n_cells_used == expected["n_cells"] and got.n_bins == expected["n_bins"]
        assert got.coverage == pytest.approx(expected["coverage"])
        if expected["di"] is None:
            assert got.di_percent is None
        else:
            checked_used += 1
            assert got.di_percent == pytest.approx(expected["di"], rel=1e-12)
        for g, value in expected["groups"].items():
            assert got.di_by_group_percent[g] == (None if value is None else pytest.approx(value, rel=1e-12))
    assert checked_used > 10  # the random case exercises used cells, not only exclusions


def test_from_sums_matches_the_sparse_cell_path():
    # Accumulator-style rows (sum, count) in shuffled order, windows without rows, sensors
    # with no baseline bins: the array path must equal the dict path window by window.
    rng = np.random.default_rng(8)
    codes, groups = ["A1", "B1", "C1"], ["A", "B", "C"]
    baseline = {
        (codes[s], b): (1.1 + 0.05 * rng.standard_normal(), int(rng.integers(1, 8)))
        for s in range(2)
        for b in range(60, 70)
    }
    rows, windows = [], [{} for _ in range(5)]
    for k in (0, 1, 3):  # windows 2 and 4 hold nothing
        for s in range(3):
            for b in rng.choice(np.arange(58, 72), size=8, replace=False):
                n = int(rng.integers(1, 9))
                mean = 1.1 + 0.05 * rng.standard_normal()
                rows.append((k, s, int(b), n, n * mean))
                windows[k][(codes[s], int(b))] = (mean, n)
    order = rng.permutation(len(rows))
    w, s, b, n, t = (np.array([rows[i][c] for i in order]) for c in range(5))
    keys = list(baseline)
    result = damage_index_from_sums(
        w, s, b, n, t,
        [codes.index(c) for c, _ in keys], [v for _, v in keys],
        [baseline[key][1] for key in keys], [baseline[key][0] for key in keys],
        5, groups, min_passages_per_bin=2,
    )  # fmt: skip
    for k in range(5):
        expected = damage_index_from_cells(
            windows[k], baseline, dict(zip(codes, groups)), min_passages_per_bin=2
        )
        got = result.window(k, codes)
        assert got.excluded == expected.excluded
        assert (got.n_cells_used, got.n_bins, got.n_baseline_cells) == (
            expected.n_cells_used,
            expected.n_bins,
            expected.n_baseline_cells,
        )
        assert got.di_percent == (None if expected.di_percent is None else pytest.approx(expected.di_percent))
    assert result.window(2, codes).di_percent is None and result.n_cells_used[4] == 0


def test_from_sums_rejects_indices_out_of_range():
    with pytest.raises(ValueError):
        damage_index_from_sums([2], [0], [1], [3], [3.3], [], [], [], [], 2, ["A"])
    with pytest.raises(ValueError):
        damage_index_from_sums([0], [1], [1], [3], [3.3], [], [], [], [], 1, ["A"])


def test_bin_columns_is_numpys_unique_with_its_inverse():
    rng = np.random.default_rng(3)
    for bins in (rng.integers(40, 80, 5000), np.array([7]), np.array([3, 9, 3, 1_000])):
        values, inverse = np.unique(bins, return_inverse=True)
        n_columns, columns = bin_columns(bins)
        assert n_columns == len(values)
        assert columns.tolist() == inverse.tolist()
    assert bin_columns(np.zeros(0, dtype=np.int64))[0] == 0
