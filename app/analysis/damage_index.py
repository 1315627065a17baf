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
    "WindowsDamageIndex",
    "bin_columns",
    "damage_index",
    "damage_index_from_cells",
    "damage_index_from_sums",
    "damage_index_windows",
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


@dataclass(frozen=True)
class WindowsDamageIndex:
    """Equation (10) for many windows against one baseline, as arrays (window on the first axis).

    The same quantities as `DamageIndex`, NaN where `DamageIndex` has None.

    Attributes
    ----------
    di_percent : ndarray, shape (n_windows,)
        Overall DI, percent.
    groups : tuple of str
        Group labels, in order of first appearance among the sensor rows.
    di_by_group_percent : ndarray, shape (n_windows, n_groups)
        DI per group, percent, columns in `groups` order.
    di_by_sensor_percent : ndarray, shape (n_windows, n_sensors)
        Per-sensor term x 100, percent.
    n_cells_used, n_bins, n_sensors_used : ndarray of int, shape (n_windows,)
    n_baseline_cells : int
        Cells passing the baseline rules (the same for every window).
    coverage : ndarray, shape (n_windows,)
    excluded : ndarray of int, shape (n_windows, len(EXCLUSION_REASONS))
        Columns in `EXCLUSION_REASONS` order.
    """

    di_percent: NDArray[np.float64]
    groups: tuple[str, ...]
    di_by_group_percent: NDArray[np.float64]
    di_by_sensor_percent: NDArray[np.float64]
    n_cells_used: NDArray[np.int64]
    n_bins: NDArray[np.int64]
    n_sensors_used: NDArray[np.int64]
    n_baseline_cells: int
    coverage: NDArray[np.float64]
    excluded: NDArray[np.int64]

    def window(self, k: int, sensor_codes: Sequence[str]) -> DamageIndex:
        """Window ``k`` as a `DamageIndex` (``sensor_codes`` name the sensor rows)."""

        def opt(value: float) -> float | None:
            return None if np.isnan(value) else float(value)

        return DamageIndex(
            di_percent=opt(self.di_percent[k]),
            di_by_group_percent={g: opt(v) for g, v in zip(self.groups, self.di_by_group_percent[k])},
            di_by_sensor_percent={
                str(c): opt(v) for c, v in zip(sensor_codes, self.di_by_sensor_percent[k], strict=True)
            },
            n_cells_used=int(self.n_cells_used[k]),
            n_bins=int(self.n_bins[k]),
            n_sensors_used=int(self.n_sensors_used[k]),
            n_baseline_cells=self.n_baseline_cells,
            coverage=float(self.coverage[k]),
            excluded={r: int(n) for r, n in zip(EXCLUSION_REASONS, self.excluded[k], strict=True)},
        )


def _check_rules(min_passages_per_bin: int, min_dynamic_increment: float) -> None:
    if min_passages_per_bin < 1:
        raise ValueError("min_passages_per_bin must be >= 1")
    if not min_dynamic_increment >= 0:
        raise ValueError("min_dynamic_increment must be >= 0")


def damage_index_windows(
    window_daf_mean: ArrayLike,
    window_count: ArrayLike,
    baseline_daf_mean: ArrayLike,
    baseline_count: ArrayLike,
    sensor_groups: Sequence[str],
    *,
    min_passages_per_bin: int = DEFAULT_MIN_PASSAGES_PER_BIN,
    min_dynamic_increment: float = DEFAULT_MIN_DYNAMIC_INCREMENT,
) -> WindowsDamageIndex:
    """Damage index of many windows against one baseline, vectorised over the windows.

    The one implementation of equation (10) and its rules (module docstring); `damage_index`
    is this with a single window.

    Parameters
    ----------
    window_daf_mean : array_like, shape (n_windows, n_sensors, n_bins)
        Mean DAF of each window per sensor and velocity bin (NaN where empty).
    window_count : array_like of int, shape (n_windows, n_sensors, n_bins)
        Passages behind each window mean.
    baseline_daf_mean : array_like, shape (n_sensors, n_bins)
        Mean DAF of the healthy baseline, same cells.
    baseline_count : array_like of int, shape (n_sensors, n_bins)
        Passages behind each baseline mean.
    sensor_groups : sequence of str, length n_sensors
        Group (section) label of each sensor row.
    min_passages_per_bin, min_dynamic_increment
        As in `damage_index`.

    Returns
    -------
    WindowsDamageIndex

    Examples
    --------
    Two windows of one sensor and one bin against a baseline DAF of 1.2 (increment 0.2):

    >>> r = damage_index_windows([[[1.26]], [[1.2]]], [[[5]], [[5]]], [[1.2]], [[5]], ["A"])
    >>> [round(float(v), 6) for v in r.di_percent]
    [30.0, 0.0]
    """
    w_mean = np.asarray(window_daf_mean, dtype=np.float64)
    if w_mean.ndim != 3:
        raise ValueError(f"window_daf_mean must be 3-D (n_windows, n_sensors, n_bins), got {w_mean.shape}")
    shape = w_mean.shape
    w_count = np.asarray(window_count, dtype=np.float64)
    if w_count.shape != shape:
        raise ValueError(f"window_count has shape {w_count.shape}, expected {shape}")
    b_mean = _as_cells("baseline_daf_mean", baseline_daf_mean, shape[1:])
    b_count = _as_cells("baseline_count", baseline_count, shape[1:])
    n_windows, n_sensors, _ = shape
    groups = [str(g) for g in sensor_groups]
    if len(groups) != n_sensors:
        raise ValueError("sensor_groups needs one entry per sensor row")
    _check_rules(min_passages_per_bin, min_dynamic_increment)

    with np.errstate(invalid="ignore"):
        increment = np.abs(b_mean - 1.0)
        # Failing conditions in the documented order; the first one true names the reason.
        # Baseline conditions are (n_sensors, n_bins) and broadcast over the windows.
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
    remaining = (w_count > 0) | (b_count > 0)
    excluded = np.zeros((n_windows, len(EXCLUSION_REASONS)), dtype=np.int64)
    baseline_ok = np.ones(shape[1:], dtype=bool)
    for k, reason in enumerate(EXCLUSION_REASONS):
        failing = remaining & conditions[reason]
        excluded[:, k] = failing.sum(axis=(1, 2))
        remaining &= ~failing
        if reason.startswith("baseline_"):
            baseline_ok &= ~conditions[reason]
    used = remaining

    ratio = np.zeros(shape)
    np.divide(np.abs(w_mean - b_mean), increment, out=ratio, where=used)
    cells_per_sensor = used.sum(axis=2)
    sensor_used = cells_per_sensor > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        per_sensor = np.where(sensor_used, ratio.sum(axis=2) / cells_per_sensor, np.nan)

    def mean_percent(rows: NDArray[np.bool_]) -> NDArray[np.float64]:
        chosen = sensor_used & rows
        n = chosen.sum(axis=1)
        total = np.where(chosen, per_sensor, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, total / n * 100.0, np.nan)

    group_labels = tuple(dict.fromkeys(groups))
    group_array = np.asarray(groups, dtype=object)
    by_group = np.empty((n_windows, len(group_labels)))
    for j, g in enumerate(group_labels):
        by_group[:, j] = mean_percent(group_array == g)
    n_cells_used = used.sum(axis=(1, 2))
    n_baseline_cells = int(baseline_ok.sum())
    return WindowsDamageIndex(
        di_percent=mean_percent(np.ones(n_sensors, dtype=bool)),
        groups=group_labels,
        di_by_group_percent=by_group,
        di_by_sensor_percent=per_sensor * 100.0,
        n_cells_used=n_cells_used,
        n_bins=used.any(axis=1).sum(axis=1),
        n_sensors_used=sensor_used.sum(axis=1),
        n_baseline_cells=n_baseline_cells,
        coverage=n_cells_used / n_baseline_cells if n_baseline_cells else np.zeros(n_windows),
        excluded=excluded,
    )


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

    Examples
    --------
    >>> di = damage_index([[1.26]], [[5]], [[1.2]], [[5]], ["A"])
    >>> round(di.di_percent, 6), di.coverage
    (30.0, 1.0)
    """
    w_mean = _as_cells("window_daf_mean", window_daf_mean, None)
    shape = w_mean.shape
    w_count = _as_cells("window_count", window_count, shape)
    b_mean = _as_cells("baseline_daf_mean", baseline_daf_mean, shape)
    b_count = _as_cells("baseline_count", baseline_count, shape)
    n_sensors = shape[0]
    codes = [str(i) for i in range(n_sensors)] if sensor_codes is None else [str(c) for c in sensor_codes]
    if len(sensor_groups) != n_sensors or len(codes) != n_sensors:
        raise ValueError("sensor_groups and sensor_codes need one entry per sensor row")
    result = damage_index_windows(
        w_mean[np.newaxis],
        w_count[np.newaxis],
        b_mean,
        b_count,
        sensor_groups,
        min_passages_per_bin=min_passages_per_bin,
        min_dynamic_increment=min_dynamic_increment,
    )
    return result.window(0, codes)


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


def bin_columns(velocity_bins: np.ndarray) -> tuple[int, np.ndarray]:
    """The bins present, in order, as dense columns: their number and each value's column.

    What ``np.unique(velocity_bins, return_inverse=True)`` gives, without sorting the ~10^5
    cells of a year: bin indices span a small range (speeds over bin widths), so a presence
    table over that range finds them and maps each bin to its column in O(n).

    >>> n, columns = bin_columns(np.array([62, 60, 62, 65]))
    >>> n, columns.tolist()
    (3, [1, 0, 1, 2])
    """
    if not velocity_bins.size:
        return 0, np.zeros(0, dtype=np.int64)
    low = int(velocity_bins.min())
    present = np.zeros(int(velocity_bins.max()) - low + 1, dtype=bool)
    present[velocity_bins - low] = True
    column_of = np.cumsum(present) - 1
    return int(column_of[-1]) + 1, column_of[velocity_bins - low]


def damage_index_from_sums(
    window_index: ArrayLike,
    sensor_index: ArrayLike,
    velocity_bin: ArrayLike,
    count: ArrayLike,
    sum_daf: ArrayLike,
    baseline_sensor_index: ArrayLike,
    baseline_velocity_bin: ArrayLike,
    baseline_count: ArrayLike,
    baseline_daf_mean: ArrayLike,
    n_windows: int,
    sensor_groups: Sequence[str],
    *,
    min_passages_per_bin: int = DEFAULT_MIN_PASSAGES_PER_BIN,
    min_dynamic_increment: float = DEFAULT_MIN_DYNAMIC_INCREMENT,
) -> WindowsDamageIndex:
    """`damage_index_windows` from sparse accumulator and baseline cells, as a database stores them.

    Parameters
    ----------
    window_index, sensor_index : array_like of int, shape (n_cells,)
        Window (``0 .. n_windows - 1``) and sensor row (``0 .. n_sensors - 1``) of each
        accumulator cell; each (window, sensor, bin) appears at most once.
    velocity_bin : array_like of int, shape (n_cells,)
        Velocity bin index of each cell.
    count : array_like of int, shape (n_cells,)
        DAF values summed in the cell; cells with ``count <= 0`` are empty.
    sum_daf : array_like, shape (n_cells,)
        Sum of those DAF values (the cell mean is ``sum_daf / count``).
    baseline_sensor_index, baseline_velocity_bin : array_like of int, shape (n_bins_baseline,)
        Sensor row and velocity bin of each baseline cell, each pair at most once.
    baseline_count : array_like of int, shape (n_bins_baseline,)
        Passages behind each baseline mean.
    baseline_daf_mean : array_like, shape (n_bins_baseline,)
        Baseline mean DAF.
    n_windows : int
        Windows to assess (a window without cells gets no DI).
    sensor_groups : sequence of str, length n_sensors
        Group label of each sensor row.
    min_passages_per_bin, min_dynamic_increment
        As in `damage_index`.

    Returns
    -------
    WindowsDamageIndex

    Examples
    --------
    Window 0 has a mean of 1.26 (5 passages) at the one baseline bin (1.2), window 1 nothing:

    >>> r = damage_index_from_sums([0], [0], [60], [5], [6.3], [0], [60], [5], [1.2], 2, ["A"])
    >>> [round(float(v), 6) for v in r.di_percent], r.n_cells_used.tolist()
    ([30.0, nan], [1, 0])
    """
    w = np.asarray(window_index, dtype=np.int64)
    s = np.asarray(sensor_index, dtype=np.int64)
    b = np.asarray(velocity_bin, dtype=np.int64)
    n = np.asarray(count, dtype=np.int64)
    t = np.asarray(sum_daf, dtype=np.float64)
    bs = np.asarray(baseline_sensor_index, dtype=np.int64)
    bb = np.asarray(baseline_velocity_bin, dtype=np.int64)
    bn = np.asarray(baseline_count, dtype=np.int64)
    bm = np.asarray(baseline_daf_mean, dtype=np.float64)
    n_sensors = len(sensor_groups)
    for name, index, bound in (("window_index", w, n_windows), ("sensor_index", s, n_sensors)):
        if index.size and (index.min() < 0 or index.max() >= bound):
            raise ValueError(f"{name} out of range")
    if bs.size and (bs.min() < 0 or bs.max() >= n_sensors):
        raise ValueError("baseline_sensor_index out of range")
    keep = n > 0
    w, s, b, n, t = w[keep], s[keep], b[keep], n[keep], t[keep]
    n_columns, columns = bin_columns(np.concatenate([b, bb]))
    shape = (n_windows, n_sensors, n_columns)
    flat = (w * n_sensors + s) * n_columns + columns[: len(b)]
    w_count = np.zeros(shape)
    w_sum = np.zeros(shape)
    w_count.reshape(-1)[flat] = n
    w_sum.reshape(-1)[flat] = t
    with np.errstate(invalid="ignore", divide="ignore"):
        w_mean = np.where(w_count > 0, w_sum / w_count, np.nan)
    b_mean = np.full(shape[1:], np.nan)
    b_count = np.zeros(shape[1:])
    b_col = columns[len(b) :]
    b_mean[bs, b_col] = bm
    b_count[bs, b_col] = bn
    return damage_index_windows(
        w_mean,
        w_count,
        b_mean,
        b_count,
        sensor_groups,
        min_passages_per_bin=min_passages_per_bin,
        min_dynamic_increment=min_dynamic_increment,
    )
