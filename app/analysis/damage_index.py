"""DAF-based damage index, paper equation (10), over (sensor, velocity bin) cells.

Equation (10)::

    DI = [ 1/n sum_i ( 1/m sum_j | (DAF_ij,2 - DAF_ij,1) / (DAF_ij,1 - 1) | ) ] x 100

with ``DAF_ij,1`` the healthy baseline's mean DAF and ``DAF_ij,2`` the assessed window's mean DAF
at sensor ``i`` and velocity bin ``j``.

Which cells count. A cell (i, j) is used only when all of these hold:

* the baseline has at least ``min_passages_per_bin`` passages in it, and its mean is finite;
* ``|DAF_ij,1 - 1| >= min_dynamic_increment`` (default 0.01): the denominator is the healthy
  dynamic increment, and a bin whose baseline is barely dynamic turns noise into huge ratios;
* the window has at least ``min_passages_per_bin`` passages in it, and its mean is finite.

Every cell that holds data in the window or the baseline but is not used is counted under the
first failing rule, in the order baseline_missing, baseline_thin, baseline_non_finite,
baseline_near_one, window_missing, window_thin, window_non_finite.

Generalisation of equation (10). Real traffic does not give every sensor the same bins, so ``m``
becomes ``m_i``, the number of bins used for sensor ``i``, and ``n`` is the number of sensors with at
least one used bin. When every sensor has the same ``m`` used bins this is exactly equation (10).
The DI of a sensor group (section A, B, C) is the same formula over that group's sensors only.

Coverage = cells used / cells that pass the baseline rules: the share of the usable healthy pattern
that the window revisits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_MIN_DYNAMIC_INCREMENT",
    "DEFAULT_MIN_PASSAGES_PER_BIN",
    "EXCLUSION_REASONS",
    "DamageIndex",
    "damage_index",
    "damage_index_from_cells",
    "mean_and_std_from_sums",
]

DEFAULT_MIN_PASSAGES_PER_BIN = 3
"""Passages a bin needs, in the window and in the baseline, to count."""

DEFAULT_MIN_DYNAMIC_INCREMENT = 0.01
"""Smallest ``|baseline DAF - 1|`` a bin needs to count."""

EXCLUSION_REASONS = (
    "baseline_missing",
    "baseline_thin",
    "baseline_non_finite",
    "baseline_near_one",
    "window_missing",
    "window_thin",
    "window_non_finite",
)


@dataclass(frozen=True)
class DamageIndex:
    """Equation (10) with its bookkeeping.

    Attributes
    ----------
    di_percent : float or None
        Overall DI, percent; None when no cell is used.
    di_by_group_percent : dict of str to float or None
        DI per sensor group (every group given, None where none of its cells is used), percent.
    di_by_sensor_percent : dict of str to float or None
        Per-sensor term ``1/m_i sum_j |...|`` x 100 (None where none of its cells is used).
    n_cells_used : int
        (sensor, bin) cells in the sum.
    n_bins : int
        Distinct velocity bins with at least one used cell.
    n_sensors_used : int
        Sensors with at least one used cell (the ``n`` of equation (10)).
    n_baseline_cells : int
        Cells passing the baseline rules (count, finite, increment): the coverage denominator.
    coverage : float
        ``n_cells_used / n_baseline_cells``; 0.0 when the baseline has no usable cell.
    excluded : dict of str to int
        Cells holding data but not used, by the first rule they fail (keys `EXCLUSION_REASONS`).
    """

    di_percent: float | None
    di_by_group_percent: dict[str, float | None]
    di_by_sensor_percent: dict[str, float | None]
    n_cells_used: int
    n_bins: int
    n_sensors_used: int
    n_baseline_cells: int
    coverage: float
    excluded: dict[str, int]


def mean_and_std_from_sums(
    count: ArrayLike, total: ArrayLike, total_sq: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean and sample standard deviation from accumulators (count, sum, sum of squares).

    Parameters
    ----------
    count : array_like of int
        Number of values, >= 0.
    total : array_like
        Sum of the values.
    total_sq : array_like
        Sum of the squared values.

    Returns
    -------
    mean : ndarray, float64
        ``total / count``; NaN where ``count == 0``.
    std : ndarray, float64
        Sample standard deviation (``ddof=1``) where ``count >= 2``; 0.0 where ``count == 1``;
        NaN where ``count == 0``. The variance ``(total_sq - total * mean) / (count - 1)`` is
        clipped at zero, since rounding can take it a few ulps below zero when the values are equal.
        Relative error of the variance is about ``eps * mean**2 / var`` (1e-10 for DAFs near 1 with
        a standard deviation of 1e-3), ample for float64 accumulators.
        Arrays broadcast; 0-d arrays for scalar input.
    """
    n = np.asarray(count, dtype=np.float64)
    s = np.asarray(total, dtype=np.float64)
    s2 = np.asarray(total_sq, dtype=np.float64)
    if np.any(n < 0):
        raise ValueError("count must be >= 0")
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.where(n > 0, s / n, np.nan)
        var = np.where(n >= 2, (s2 - s * mean) / (n - 1.0), 0.0)
    std = np.sqrt(np.maximum(var, 0.0))
    std = np.where(n > 0, std, np.nan)
    return mean, std


def _as_cells(name: str, values: ArrayLike, shape: tuple[int, ...] | None) -> NDArray[np.float64]:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_sensors, n_bins), got shape {array.shape}")
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name} has shape {array.shape}, expected {shape}")
    return array


def damage_index(
    window_daf_mean: ArrayLike,
    window_count: ArrayLike,
    baseline_daf_mean: ArrayLike,
    baseline_count: ArrayLike,
    sensor_groups: Sequence[str],
    sensor_codes: Sequence[str] | None = None,
    *,
    min_passages_per_bin: int = DEFAULT_MIN_PASSAGES_PER_BIN,
    min_dynamic_increment: float = DEFAULT_MIN_DYNAMIC_INCREMENT,
) -> DamageIndex:
    """Damage index of a window against a baseline (equation (10), rules in the module docstring).

    Parameters
    ----------
    window_daf_mean : array_like, shape (n_sensors, n_bins)
        Mean DAF of the window per sensor and velocity bin (NaN where empty).
    window_count : array_like of int, shape (n_sensors, n_bins)
        Passages behind each window mean.
    baseline_daf_mean : array_like, shape (n_sensors, n_bins)
        Mean DAF of the healthy baseline, same cells.
    baseline_count : array_like of int, shape (n_sensors, n_bins)
        Passages behind each baseline mean.
    sensor_groups : sequence of str, length n_sensors
        Group (section) label of each sensor row, e.g. "A".
    sensor_codes : sequence of str, optional
        Code of each sensor row, keys of `DamageIndex.di_by_sensor_percent`; default "0", "1", ...
    min_passages_per_bin : int, optional
        Passages a cell needs in the window and in the baseline, >= 1.
    min_dynamic_increment : float, optional
        Smallest ``|baseline DAF - 1|`` a cell needs, >= 0.

    Returns
    -------
    DamageIndex
    """
    w_mean = _as_cells("window_daf_mean", window_daf_mean, None)
    shape = w_mean.shape
    w_count = _as_cells("window_count", window_count, shape)
    b_mean = _as_cells("baseline_daf_mean", baseline_daf_mean, shape)
    b_count = _as_cells("baseline_count", baseline_count, shape)
    n_sensors = shape[0]
    groups = [str(g) for g in sensor_groups]
    codes = [str(i) for i in range(n_sensors)] if sensor_codes is None else [str(c) for c in sensor_codes]
    if len(groups) != n_sensors or len(codes) != n_sensors:
        raise ValueError("sensor_groups and sensor_codes need one entry per sensor row")
    if min_passages_per_bin < 1:
        raise ValueError("min_passages_per_bin must be >= 1")
    if not min_dynamic_increment >= 0:
        raise ValueError("min_dynamic_increment must be >= 0")

    with np.errstate(invalid="ignore"):
        increment = np.abs(b_mean - 1.0)
        # Failing conditions in the documented order; the first one true names the reason.
        conditions = {
            "baseline_missing": b_count <= 0,
            "baseline_thin": b_count < min_passages_per_bin,
            "baseline_non_finite": ~np.isfinite(b_mean),
            # > 0 as well: a flat-lined gauge (DAF exactly 1) has no dynamic increment to divide by.
            "baseline_near_one": ~((increment >= min_dynamic_increment) & (increment > 0)),
            "window_missing": w_count <= 0,
            "window_thin": w_count < min_passages_per_bin,
            "window_non_finite": ~np.isfinite(w_mean),
        }
    has_data = (w_count > 0) | (b_count > 0)
    remaining = has_data.copy()
    excluded: dict[str, int] = {}
    baseline_ok = np.ones(shape, dtype=bool)
    for reason in EXCLUSION_REASONS:
        failing = remaining & conditions[reason]
        excluded[reason] = int(failing.sum())
        remaining &= ~failing
        if reason.startswith("baseline_"):
            baseline_ok &= ~conditions[reason]
    used = remaining

    ratio = np.zeros(shape)
    np.divide(np.abs(w_mean - b_mean), increment, out=ratio, where=used)
    cells_per_sensor = used.sum(axis=1)
    sensor_used = cells_per_sensor > 0
    per_sensor = np.full(n_sensors, np.nan)
    per_sensor[sensor_used] = ratio[sensor_used].sum(axis=1) / cells_per_sensor[sensor_used]

    def mean_percent(rows: NDArray[np.bool_]) -> float | None:
        chosen = rows & sensor_used
        return float(per_sensor[chosen].mean() * 100.0) if chosen.any() else None

    group_array = np.asarray(groups, dtype=object)
    n_cells_used = int(used.sum())
    n_baseline_cells = int(baseline_ok.sum())
    return DamageIndex(
        di_percent=mean_percent(np.ones(n_sensors, dtype=bool)),
        di_by_group_percent={g: mean_percent(group_array == g) for g in dict.fromkeys(groups)},
        di_by_sensor_percent={
            code: (float(per_sensor[i] * 100.0) if sensor_used[i] else None) for i, code in enumerate(codes)
        },
        n_cells_used=n_cells_used,
        n_bins=int(used.any(axis=0).sum()),
        n_sensors_used=int(sensor_used.sum()),
        n_baseline_cells=n_baseline_cells,
        coverage=n_cells_used / n_baseline_cells if n_baseline_cells else 0.0,
        excluded=excluded,
    )


def damage_index_from_cells(
    window: Mapping[tuple[str, int], tuple[float, int]],
    baseline: Mapping[tuple[str, int], tuple[float, int]],
    sensor_groups: Mapping[str, str],
    *,
    min_passages_per_bin: int = DEFAULT_MIN_PASSAGES_PER_BIN,
    min_dynamic_increment: float = DEFAULT_MIN_DYNAMIC_INCREMENT,
) -> DamageIndex:
    """`damage_index` from sparse cells, as a database hands them over.

    Parameters
    ----------
    window : mapping of (sensor_code, bin_index) to (mean_daf, count)
        The window's cells; absent cells are empty.
    baseline : mapping of (sensor_code, bin_index) to (mean_daf, count)
        The baseline's cells.
    sensor_groups : mapping of sensor_code to group
        The bridge's sensors; these define the rows (in the mapping's order).
    min_passages_per_bin, min_dynamic_increment
        As in `damage_index`.

    Returns
    -------
    DamageIndex

    Raises
    ------
    ValueError
        If a cell names a sensor that is not in `sensor_groups`.
    """
    codes = list(sensor_groups)
    row_of = {code: i for i, code in enumerate(codes)}
    unknown = {code for code, _ in (*window, *baseline)} - row_of.keys()
    if unknown:
        raise ValueError(f"cells name sensors not in sensor_groups: {sorted(unknown)}")
    bins = sorted({b for _, b in (*window, *baseline)})
    col_of = {b: j for j, b in enumerate(bins)}
    shape = (len(codes), len(bins))

    def dense(cells: Mapping[tuple[str, int], tuple[float, int]]) -> tuple[np.ndarray, np.ndarray]:
        mean = np.full(shape, np.nan)
        count = np.zeros(shape, dtype=np.int64)
        for (code, b), (value, n) in cells.items():
            mean[row_of[code], col_of[b]] = value
            count[row_of[code], col_of[b]] = n
        return mean, count

    w_mean, w_count = dense(window)
    b_mean, b_count = dense(baseline)
    return damage_index(
        w_mean,
        w_count,
        b_mean,
        b_count,
        [sensor_groups[c] for c in codes],
        codes,
        min_passages_per_bin=min_passages_per_bin,
        min_dynamic_increment=min_dynamic_increment,
    )
