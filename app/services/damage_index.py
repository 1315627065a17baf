"""Stored damage index of each window: recomputed from accumulators and the active baseline.

A window's DI is a function of its accumulators and the active baseline only, so
this module never reads a trace: activating a baseline recomputes every window from
one query over the accumulator table, on numpy arrays (no Python object per row).

Beside the DI, each window gets the calibrated damage score (`app.analysis.damage_score`)
and the DI's noise floor, from the same accumulator cells and the baseline's bins (their
count, mean and std) and stored calibration: no extra query, and a rebuild stays exact. A
bridge with temperature bins (`app.analysis.temperature_bins`) scores (sensor, velocity x
temperature) cells instead, summed from the DAF rows of the windows' passages and of the
baseline's members (one query each; `load_bins`, `temperature_window_cells`): no accumulator
of its own, so no bridge that does not opt in pays for them on the write path.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from datetime import UTC, datetime, timedelta
from itertools import chain

import numpy as np
from sqlalchemy.orm import Session

from app.alerts.evaluation import on_windows_recomputed as on_windows_changed
from app.analysis.damage_index import WindowsDamageIndex, bin_columns, damage_index_from_sums
from app.analysis.damage_score import (
    UNCALIBRATED,
    ScoreCalibration,
    damage_scores,
    di_noise_floor_percents,
    pooled_residual_sd,
)
from app.analysis.temperature_bins import cell_keys, cell_statistics, temperature_bins
from app.db.models import Bridge
from app.db.repositories.baselines import (
    BinArrays,
    MemberDafs,
    active_baseline_id,
    baseline_bin_arrays,
    member_daf_matrix,
)
from app.db.repositories.dafs import window_daf_rows
from app.db.repositories.windows import (
    AccumulatorArrays,
    BridgeState,
    WindowDi,
    accumulator_array_chunks,
    accumulator_arrays,
    store_window_di,
    window_starts_of,
)

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_US = timedelta(microseconds=1)

#: Compute the damage score and noise floor with the DI. Off only in bench/bench_score.py,
#: to measure what the score costs the worker; with it off the score columns are null.
SCORE_ENABLED = True


def to_epoch_us(moment: datetime) -> int:
    """Microseconds since the Unix epoch of an aware datetime (exact, no float)."""
    return (moment - _EPOCH) // _US


@dataclass(frozen=True)
class SensorLayout:
    """A bridge's sensors in row order: what maps stored sensor ids to DI rows.

    Sensors are fixed when a bridge is registered, so a worker keeps this per bridge.
    """

    sensor_ids: tuple[int, ...]
    codes: tuple[str, ...]
    groups: tuple[str, ...]
    _sorted_ids: np.ndarray = field(init=False, repr=False, compare=False)
    _rows_of_sorted: np.ndarray = field(init=False, repr=False, compare=False)
    id_of_code: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "id_of_code", dict(zip(self.codes, self.sensor_ids, strict=True)))
        ids = np.asarray(self.sensor_ids, dtype=np.int64)
        order = np.argsort(ids, kind="stable")
        object.__setattr__(self, "_sorted_ids", ids[order])
        object.__setattr__(self, "_rows_of_sorted", order)

    @classmethod
    def of(cls, bridge: Bridge) -> SensorLayout:
        sensors = bridge.sensors
        return cls(
            tuple(s.id for s in sensors),
            tuple(s.code for s in sensors),
            tuple(s.sensor_group for s in sensors),
        )

    def rows(self, sensor_ids: np.ndarray) -> np.ndarray:
        """Row of each sensor id; -1 for ids that are not this bridge's."""
        if not self.sensor_ids:
            return np.full(len(sensor_ids), -1, dtype=np.int64)
        pos = np.clip(np.searchsorted(self._sorted_ids, sensor_ids), 0, len(self._sorted_ids) - 1)
        found = self._sorted_ids[pos] == sensor_ids
        return np.where(found, self._rows_of_sorted[pos], -1)


@dataclass(frozen=True)
class DiRules:
    """The bridge's settings that a window's DI depends on, besides the data."""

    min_passages_per_bin: int
    min_dynamic_increment: float
    window_s: int  # bounds the passages a temperature-binned score reads


@dataclass
class BinsCache:
    """The active baselines' bins, kept between a worker's batches.

    Keyed by (bridge, baseline, bridge row version): `BridgeState.version` changes
    whenever a baseline's bins could have changed, so a stale entry is never used.
    Without a version (SQLite) nothing is kept.
    """

    entries: dict[int, tuple[tuple[int, int], BinArrays | None]] = field(default_factory=dict)
    hits: int = 0
    misses: int = 0

    def get(
        self, session: Session, bridge_id: int, baseline_id: int, version: int | None, layout: SensorLayout
    ) -> BinArrays | None:
        if version is None:
            return load_bins(session, baseline_id, layout)
        key = (baseline_id, version)
        cached = self.entries.get(bridge_id)
        if cached is not None and cached[0] == key:
            self.hits += 1
            return cached[1]
        self.misses += 1
        bins = load_bins(session, baseline_id, layout)
        self.entries[bridge_id] = (key, bins)
        return bins


def temperature_bin_width_of(bins: BinArrays) -> float | None:
    """The temperature bin width the baseline's score calibration was made with (None: none)."""
    return None if bins.calibration is None else bins.calibration.temperature_bin_width_c


def binned_members(members: MemberDafs, width_c: float) -> tuple[np.ndarray, np.ndarray]:
    """The members a temperature-binned score is built from (single-truck, with a temperature):
    their DAF rows and (velocity x temperature) cell keys. The calibration and the baseline's
    cells both take them from here, so they see the same passages."""
    keep = np.isfinite(members.temperature_c) & ~members.multiple_presence
    keys = cell_keys(members.velocity_bin[keep], temperature_bins(members.temperature_c[keep], width_c))
    return members.daf[keep], keys


def load_bins(session: Session, baseline_id: int, layout: SensorLayout) -> BinArrays | None:
    """The baseline's bins and calibration and, for a temperature-binned calibration, its
    (sensor, velocity x temperature) cells from the members' DAF rows (one more query)."""
    bins = baseline_bin_arrays(session, baseline_id)
    width = None if bins is None else temperature_bin_width_of(bins)
    if bins is None or width is None:
        return bins
    daf, keys = binned_members(member_daf_matrix(session, baseline_id, layout.sensor_ids), width)
    column, key, count, mean, std = cell_statistics(daf, keys)
    sensor_ids = np.asarray(layout.sensor_ids, dtype=np.int64)[column]
    cells = BinArrays(bins.vehicle_class, sensor_ids, key, count, mean, std, bins.calibration)
    return replace(bins, score_cells=cells)


def _finite_or_none(value: float) -> float | None:
    # JSON (and so PostgreSQL's json type) has no NaN or infinity.
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class WindowCells:
    """Accumulator cells of some windows, as row positions: what the DI and the score read.

    Cells of other windows, of sensors that are not the bridge's, and empty ones are left out;
    `window_cells` maps them once for both computations (an activation has ~10^5 of them).
    """

    n_windows: int
    window_index: np.ndarray  # position in the window_starts given
    sensor_row: np.ndarray
    velocity_bin: np.ndarray
    count: np.ndarray
    sum_daf: np.ndarray


def window_cells(
    layout: SensorLayout, window_starts: Sequence[datetime], accumulators: AccumulatorArrays
) -> WindowCells:
    """The accumulator rows of ``window_starts`` and the bridge's sensors, by window and sensor row."""
    acc = accumulators
    starts_us = np.array([(s - _EPOCH) // _US for s in window_starts], dtype=np.int64)
    order = np.argsort(starts_us)
    sorted_us = starts_us[order]
    pos = np.clip(np.searchsorted(sorted_us, acc.window_start_us), 0, max(len(sorted_us) - 1, 0))
    rows = layout.rows(acc.sensor_id)
    keep = (rows >= 0) & (acc.count > 0)
    if len(sorted_us):
        keep &= sorted_us[pos] == acc.window_start_us
    else:
        keep[:] = False
    return WindowCells(
        len(window_starts),
        order[pos[keep]],
        rows[keep],
        acc.velocity_bin[keep],
        acc.count[keep],
        acc.sum_daf[keep],
    )


def temperature_window_cells(
    session: Session,
    bridge_id: int,
    layout: SensorLayout,
    rules: DiRules,
    bins: BinArrays,
    window_starts: Sequence[datetime],
) -> WindowCells:
    """The windows' (sensor, velocity x temperature) cells, summed from their passages' DAF rows
    (single-truck passages with a temperature, of the baseline's class): what a
    temperature-binned score compares with the baseline's `load_bins` cells."""
    width = temperature_bin_width_of(bins)
    if width is None:
        raise ValueError("the baseline's calibration is not temperature-binned")
    rows = window_daf_rows(session, bridge_id, bins.vehicle_class, window_starts, rules.window_s)
    keys = cell_keys(rows.velocity_bin, temperature_bins(rows.temperature_c, width))
    cells, cell = np.unique(
        np.stack([rows.window_start_us, rows.sensor_id, keys], axis=1), axis=0, return_inverse=True
    )
    cell = cell.reshape(-1)
    count = np.bincount(cell, minlength=len(cells))
    total = np.bincount(cell, weights=rows.daf, minlength=len(cells))
    sums = AccumulatorArrays(cells[:, 0], cells[:, 1], cells[:, 2], count, total)
    return window_cells(layout, window_starts, sums)


def compute_windows(
    layout: SensorLayout, rules: DiRules, bins: BinArrays, cells: WindowCells
) -> WindowsDamageIndex:
    """Equation (10) for the windows of ``cells`` against the baseline's bins."""
    baseline_rows = layout.rows(bins.sensor_id)
    known = baseline_rows >= 0
    return damage_index_from_sums(
        cells.window_index,
        cells.sensor_row,
        cells.velocity_bin,
        cells.count,
        cells.sum_daf,
        baseline_rows[known],
        bins.velocity_bin[known],
        bins.count[known],
        bins.mean_daf[known],
        cells.n_windows,
        layout.groups,
        min_passages_per_bin=rules.min_passages_per_bin,
        min_dynamic_increment=rules.min_dynamic_increment,
    )


@dataclass(frozen=True)
class WindowScores:
    """The damage score and DI noise floor of some windows, one list entry per window."""

    score: list[float | None]
    p_value: list[float | None]
    by_group: list[dict[str, float | None] | None]
    n_cells: list[int]
    noise_floor_percent: list[float | None]
    n_di_cells: list[int]  # cells the noise floor averages over: the DI's own (a check)

    @classmethod
    def empty(cls, n: int) -> WindowScores:
        return cls([None] * n, [None] * n, [None] * n, [0] * n, [None] * n, [0] * n)


def calibration_of(bins: BinArrays) -> ScoreCalibration:
    """The baseline's stored calibration; the independent-cells model if it has none."""
    c = bins.calibration
    if c is None:
        return UNCALIBRATED
    return ScoreCalibration(
        c.mean_z2,
        c.dispersion,
        c.n_pseudo_windows,
        c.passages_per_window,
        c.third_cumulant,
        per_cell_sd=c.temperature_bin_width_c is not None,
        tail_guard=c.tail_guard if c.tail_guard is not None else 1.0,
    )


@dataclass(frozen=True)
class _CellMatrices:
    """Windows' and baseline's cells as (window, sensor row, bin column) arrays."""

    w_count: np.ndarray
    w_mean: np.ndarray
    b_count: np.ndarray
    b_mean: np.ndarray
    b_std: np.ndarray


def _cell_matrices(layout: SensorLayout, bins: BinArrays, cells: WindowCells) -> _CellMatrices:
    n_windows, n_sensors = cells.n_windows, len(layout.sensor_ids)
    b_rows = layout.rows(bins.sensor_id)
    known = b_rows >= 0
    w_index, w_rows, w_bin = cells.window_index, cells.sensor_row, cells.velocity_bin
    b_rows, b_bin = b_rows[known], bins.velocity_bin[known]
    n_columns, column_of = bin_columns(np.concatenate([w_bin, b_bin]))
    w_column, b_column = column_of[: len(w_bin)], column_of[len(w_bin) :]
    w_count = np.zeros((n_windows, n_sensors, n_columns))
    w_sum = np.zeros((n_windows, n_sensors, n_columns))
    flat = (w_index * n_sensors + w_rows) * n_columns + w_column
    w_count.reshape(-1)[flat] = cells.count
    w_sum.reshape(-1)[flat] = cells.sum_daf
    b_count = np.zeros((n_sensors, n_columns))
    b_mean = np.full((n_sensors, n_columns), np.nan)
    b_std = np.full((n_sensors, n_columns), np.nan)
    b_count[b_rows, b_column] = bins.count[known]
    b_mean[b_rows, b_column] = bins.mean_daf[known]
    b_std[b_rows, b_column] = bins.std_daf[known]
    with np.errstate(invalid="ignore", divide="ignore"):
        w_mean = np.where(w_count > 0, w_sum / w_count, np.nan)
    return _CellMatrices(w_count, w_mean, b_count, b_mean, b_std)


def compute_scores(
    layout: SensorLayout,
    rules: DiRules,
    bins: BinArrays,
    cells: WindowCells,
    score_cells: WindowCells | None = None,
) -> WindowScores:
    """Damage score (overall, per group) and DI noise floor of the windows of ``cells``.

    From the same cells as `compute_windows`: the window's count and mean DAF per (sensor,
    bin) from its accumulators, the baseline's count, mean and std per bin, each sensor's
    residual sd pooled over the baseline's bins, and the baseline's stored calibration.
    The noise floor averages over the cells equation (10) uses (the bridge's DI rules).
    With a temperature-binned calibration the score compares ``score_cells``
    (`temperature_window_cells`) with the baseline's (`load_bins`) instead, each cell by its
    own baseline sd; the noise floor stays the DI's.
    """
    n_windows = cells.n_windows
    if n_windows == 0 or not layout.sensor_ids:
        return WindowScores.empty(n_windows)
    di = _cell_matrices(layout, bins, cells)
    with np.errstate(invalid="ignore"):
        increment = np.abs(di.b_mean - 1.0)
    residual_sd = pooled_residual_sd(di.b_count, di.b_std)
    calibration = calibration_of(bins)
    # Equation (10)'s cells (app.analysis.damage_index: every exclusion rule false).
    baseline_ok = (
        (di.b_count >= max(rules.min_passages_per_bin, 1))
        & np.isfinite(di.b_mean)
        & (increment >= rules.min_dynamic_increment)
        & (increment > 0)
    )
    di_used = baseline_ok & (di.w_count >= max(rules.min_passages_per_bin, 1)) & np.isfinite(di.w_mean)
    floors = di_noise_floor_percents(di.w_count, di.b_count, di.b_mean, residual_sd, di_used)
    if calibration.per_cell_sd:
        if bins.score_cells is None or score_cells is None:
            raise ValueError("a temperature-binned calibration needs the binned cells (load_bins)")
        binned = _cell_matrices(layout, bins.score_cells, score_cells)
        scores = damage_scores(
            binned.w_count,
            binned.w_mean,
            binned.b_count,
            binned.b_mean,
            binned.b_std,
            layout.groups,
            calibration,
        )
    else:
        scores = damage_scores(
            di.w_count, di.w_mean, di.b_count, di.b_mean, residual_sd, layout.groups, calibration
        )
    has_cells = (scores.n_cells > 0).tolist()
    by_group = [
        {g: _finite_or_none(v) for g, v in zip(scores.groups, row, strict=True)} if used else None
        for row, used in zip(scores.score_by_group.tolist(), has_cells, strict=True)
    ]
    return WindowScores(
        score=[_finite_or_none(v) for v in scores.score.tolist()],
        p_value=[_finite_or_none(v) for v in scores.p_value.tolist()],
        by_group=by_group,
        n_cells=scores.n_cells.tolist(),
        noise_floor_percent=[_finite_or_none(v) for v in floors.tolist()],
        n_di_cells=di_used.sum(axis=(1, 2)).tolist(),
    )


def _as_stored(
    window_starts: Sequence[datetime], result: WindowsDamageIndex | None, scores: WindowScores | None
) -> WindowDi:
    n = len(window_starts)
    s = scores if scores is not None else WindowScores.empty(n)
    if result is None:
        di: list[float | None] = [None] * n
        by_group: list[dict[str, float | None]] = [{}] * n
        n_bins, n_cells = [0] * n, [0] * n
        coverage: list[float | None] = [None] * n
    else:
        di = [_finite_or_none(v) for v in result.di_percent.tolist()]
        by_group = [
            {g: _finite_or_none(v) for g, v in zip(result.groups, row, strict=True)}
            for row in result.di_by_group_percent.tolist()
        ]
        n_bins, n_cells, coverage = (
            result.n_bins.tolist(),
            result.n_cells_used.tolist(),
            result.coverage.tolist(),
        )
    return WindowDi(
        window_start=list(window_starts),
        di_percent=di,
        di_by_group_percent=by_group,
        n_bins=n_bins,
        n_cells=n_cells,
        coverage=coverage,
        damage_score=s.score,
        damage_score_p_value=s.p_value,
        damage_score_by_group=s.by_group,
        damage_score_n_cells=s.n_cells,
        di_noise_floor_percent=s.noise_floor_percent,
    )


#: Windows per accumulator range when many are recomputed (an activation: a year is 365): the
#: server reads the ranges in parallel workers, and the next ones while this process computes.
CHUNK_WINDOWS = 64


def _computed(
    layout: SensorLayout,
    rules: DiRules,
    bins: BinArrays,
    starts: Sequence[datetime],
    accumulators: AccumulatorArrays,
    score_cells: WindowCells | None = None,
) -> WindowDi:
    cells = window_cells(layout, starts, accumulators)
    result = compute_windows(layout, rules, bins, cells)
    scores = compute_scores(layout, rules, bins, cells, score_cells) if SCORE_ENABLED else None
    return _as_stored(starts, result, scores)


def _computed_in_chunks(
    session: Session,
    bridge_id: int,
    layout: SensorLayout,
    rules: DiRules,
    bins: BinArrays,
    starts: Sequence[datetime],
) -> WindowDi:
    """`_computed` over consecutive runs of ``starts`` (sorted), each read by its start range.

    A window's DI and score depend on its own accumulators only, so the runs are independent
    and are taken in the order they arrive (each entry carries its window's start); a range may
    hold accumulators of windows not asked for, which `window_cells` leaves out.
    """
    n_chunks = math.ceil(len(starts) / CHUNK_WINDOWS)
    chunks = [
        starts[i * len(starts) // n_chunks : (i + 1) * len(starts) // n_chunks] for i in range(n_chunks)
    ]
    ranges = [(chunk[0], chunk[-1]) for chunk in chunks]
    parts = [
        _computed(layout, rules, bins, chunks[i], accumulators)
        for i, accumulators in accumulator_array_chunks(session, bridge_id, bins.vehicle_class, ranges)
    ]
    return WindowDi(*(list(chain.from_iterable(getattr(p, f.name) for p in parts)) for f in fields(WindowDi)))


def recompute_windows(
    session: Session,
    bridge_id: int,
    layout: SensorLayout,
    rules: DiRules,
    baseline_id: int | None,
    window_starts: Sequence[datetime],
    now: datetime,
    *,
    bins: BinArrays | None = None,
) -> dict[datetime, float | None]:
    """Recompute and store the DI of the given windows; return it per window start.

    The caller holds the window locks (worker) or the bridge lock (activation), and
    passes the active baseline (``bins``: its bins when already at hand). Two queries
    (the accumulators, and the bins unless given) and one bulk UPDATE; many windows are read in
    chunks (`_computed_in_chunks`).
    """
    starts = sorted(set(window_starts))
    if not starts:
        return {}
    if baseline_id is not None and bins is None:
        bins = load_bins(session, baseline_id, layout)
    if baseline_id is None or bins is None:
        store_window_di(session, bridge_id, None, _as_stored(starts, None, None), now)
        on_windows_changed(session, bridge_id, starts, now)
        return dict.fromkeys(starts)
    binned = temperature_bin_width_of(bins) is not None and SCORE_ENABLED
    if len(starts) >= 2 * CHUNK_WINDOWS and not binned:
        stored = _computed_in_chunks(session, bridge_id, layout, rules, bins, starts)
    else:
        accumulators = accumulator_arrays(session, bridge_id, bins.vehicle_class, starts)
        score_cells = (
            temperature_window_cells(session, bridge_id, layout, rules, bins, starts) if binned else None
        )
        stored = _computed(layout, rules, bins, starts, accumulators, score_cells)
    store_window_di(session, bridge_id, baseline_id, stored, now)
    # In the same transaction as the windows: a crash cannot lose a state change.
    on_windows_changed(session, bridge_id, starts, now)
    return dict(zip(stored.window_start, stored.di_percent, strict=True))


def refresh_windows(
    session: Session,
    bridge: Bridge,
    window_starts: Iterable[datetime] | None,
    now: datetime,
) -> dict[datetime, float | None]:
    """Recompute and store the DI of the given windows (all of the bridge's when None).

    The active baseline is read fresh (another transaction may have switched it). The
    caller holds the window locks or the bridge lock.
    """
    starts = window_starts_of(session, bridge.id) if window_starts is None else list(window_starts)
    return recompute_windows(
        session,
        bridge.id,
        SensorLayout.of(bridge),
        DiRules(bridge.min_passages_per_bin, bridge.min_dynamic_increment, bridge.window_s),
        active_baseline_id(session, bridge.id),
        starts,
        now,
    )


def refresh_for_state(
    session: Session,
    state: BridgeState,
    layout: SensorLayout,
    window_starts: Sequence[datetime],
    now: datetime,
    cache: BinsCache,
) -> dict[datetime, float | None]:
    """`recompute_windows` for a worker: the bridge state comes from its share lock."""
    bins = (
        cache.get(session, state.bridge_id, state.active_baseline_id, state.version, layout)
        if state.active_baseline_id is not None
        else None
    )
    return recompute_windows(
        session,
        state.bridge_id,
        layout,
        DiRules(state.min_passages_per_bin, state.min_dynamic_increment, state.window_s),
        state.active_baseline_id,
        window_starts,
        now,
        bins=bins,
    )
