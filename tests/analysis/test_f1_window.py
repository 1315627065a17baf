"""The window f1 from its sums: the column form against the one-window form, value by value."""

from __future__ import annotations

import numpy as np

from app.analysis.f1_window import F1Sums, f1_from_sum_columns, f1_from_sums, f1_sums


def test_the_columns_give_each_window_exactly_the_one_window_values():
    rng = np.random.default_rng(7)
    windows = [f1_sums(rng.normal(4.0, 0.05, n), rng.uniform(0.01, 0.1, n)) for n in range(0, 40)]
    windows += [
        F1Sums(0, 0.0, 0.0, 0.0),  # nothing summed
        F1Sums(1, 400.0, 1600.0, 6400.0),  # one estimate: no Birge ratio
        F1Sums(3, 0.0, 0.0, 0.0),  # estimates without weight
        F1Sums(2, 1e4, 4e4, 16e4 - 1e-9),  # chi2 rounds below zero
        F1Sums(5, 100.0, 400.0, 1700.0),  # spread: the Birge ratio widens the error
    ]
    means, errors = f1_from_sum_columns(*(list(column) for column in zip(*windows, strict=True)))
    for sums, mean, error in zip(windows, means, errors, strict=True):
        assert (mean, error) == f1_from_sums(sums), sums


def test_a_spread_window_is_widened_by_its_birge_ratio():
    # 4.0 and 4.5 Hz at weights 64 and 16: chi2 = 3.2 on one degree of freedom (f1_from_sums).
    means, errors = f1_from_sum_columns([2], [80.0], [64 * 4.0 + 16 * 4.5], [64 * 16.0 + 16 * 20.25])
    assert means[0] == 4.1
    assert abs(errors[0] - 0.2) < 1e-12
