"""Recording an analysed batch: the worker's one write, in the caller's transaction.

Order of the writes is the writers' locking order (see `app.db.repositories.windows`):
the bridges' rows in share mode, the passages (locked in id order, checked as still
this worker's, marked processed), the DAF rows, then per bridge its windows in key
order (created, locked and counted by one upsert), their f1 and temperature sums, the
accumulator sums, and the windows' DI recomputed from their accumulators. On PostgreSQL
each step is one statement over arrays, whatever the batch size: nine round trips, commit
included, for a batch of one bridge (plus one for the claim and its commit).

A passage of a bridge registered without f1 (`HeldPassage`) is stored ``awaiting_f1`` by the
same passage update and enters no window; such a batch takes its bridges' rows exclusively,
since the write that makes the bridge's f1 estimate stable fixes it on the bridge row and
queues its held passages again (`app.services.bridges.settle_f1_estimate`), between the
passages and the windows in the locking order.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime

import numpy as np
from sqlalchemy.orm import Session

from app.analysis.f1_window import f1_sums
from app.db.models import PassageStatus
from app.db.repositories.dafs import insert_dafs
from app.db.repositories.queue import PassageResult, finish_passages, load_sensors, release_failed
from app.db.repositories.windows import (
    CellArrays,
    WindowF1Sums,
    add_to_accumulators,
    add_to_window_f1_sums,
    share_bridges,
    upsert_windows,
)
from app.services.bridges import settle_f1_estimate
from app.services.damage_index import BinsCache, SensorLayout, refresh_for_state


@dataclass(frozen=True)
class AnalysedPassage:
    """One passage's analysis, ready to store.

    ``sensor_ids`` and ``dafs`` are aligned, one entry per sensor of the passage;
    a DAF is NaN where undefined (stored as NULL, left out of the accumulators).
    ``f1_*``: the passage's first natural frequency from its free-vibration tail
    (`app.analysis.f1.estimate_f1`), None with ``f1_reason`` when it has none.
    """

    passage_id: int
    bridge_id: int
    window_start: datetime
    window_end: datetime
    velocity_bin: int
    vehicle_class: str
    filter_span_samples: int
    sensor_ids: np.ndarray  # int64, shape (n_sensors,)
    dafs: np.ndarray  # float64, shape (n_sensors,)
    counts_in_windows: bool
    f1_hz: float | None = None
    f1_standard_error_hz: float | None = None
    f1_quality_db: float | None = None
    f1_reason: str | None = None
    temperature_c: float | None = None
    #: Why some sensors have no DAF (`app.worker.processing.missing_daf_reason`); None if all do.
    daf_reason: str | None = None


@dataclass(frozen=True)
class HeldPassage:
    """A passage of a bridge still estimating its f1 (registered without one): its f1 only.

    Stored ``awaiting_f1``: no DAF, no window, until the bridge's estimate is stable and the
    passage is processed in full (`app.services.bridges.settle_f1_estimate`).
    """

    passage_id: int
    bridge_id: int
    f1_hz: float | None
    f1_standard_error_hz: float | None
    f1_quality_db: float | None
    f1_reason: str | None


Result = AnalysedPassage | HeldPassage


@dataclass(frozen=True)
class Failure:
    passage_id: int
    error: str


@dataclass
class WorkerCache:
    """What a worker keeps between batches: sensor layouts per bridge, the active bins."""

    layouts: dict[int, SensorLayout] = field(default_factory=dict)
    bins: BinsCache = field(default_factory=BinsCache)


def sensor_layouts(
    session: Session, bridge_ids: Iterable[int], cache: WorkerCache
) -> dict[int, SensorLayout]:
    """The bridges' sensor layouts, loaded once per bridge (sensors are fixed at registration)."""
    wanted = set(bridge_ids)
    missing = wanted - cache.layouts.keys()
    if missing:
        for bridge_id, sensors in load_sensors(session, sorted(missing)).items():
            ids, codes, groups = zip(*sensors, strict=True) if sensors else ((), (), ())
            cache.layouts[bridge_id] = SensorLayout(tuple(ids), tuple(codes), tuple(groups))
    return {b: cache.layouts[b] for b in wanted if b in cache.layouts}


def window_cells(results: Sequence[AnalysedPassage]) -> CellArrays:
    """Count, sum and sum of squares of the finite DAFs per (window, class, sensor, bin) cell."""
    counted = [r for r in results if r.counts_in_windows]
    starts = sorted({r.window_start for r in counted})
    classes = sorted({r.vehicle_class for r in counted})
    if not counted:
        empty = np.empty(0, dtype=np.int64)
        return CellArrays(starts, classes, empty, empty, empty, empty, empty, np.empty(0), np.empty(0))
    window_of = {s: i for i, s in enumerate(starts)}
    class_of = {c: i for i, c in enumerate(classes)}
    sizes = [len(r.sensor_ids) for r in counted]
    keys = np.stack(
        [
            np.repeat([window_of[r.window_start] for r in counted], sizes),
            np.repeat([class_of[r.vehicle_class] for r in counted], sizes),
            np.concatenate([r.sensor_ids for r in counted]),
            np.repeat([r.velocity_bin for r in counted], sizes),
        ]
    ).astype(np.int64)
    daf = np.concatenate([r.dafs for r in counted])
    finite = np.isfinite(daf)
    keys, daf = keys[:, finite], daf[finite]
    cells, inverse = np.unique(keys, axis=1, return_inverse=True)
    inverse = inverse.reshape(-1)
    return CellArrays(
        window_starts=starts,
        vehicle_classes=classes,
        window_index=cells[0],
        class_index=cells[1],
        sensor_id=cells[2],
        velocity_bin=cells[3],
        count=np.bincount(inverse, minlength=cells.shape[1]),
        sum_daf=np.bincount(inverse, weights=daf, minlength=cells.shape[1]),
        sum_sq_daf=np.bincount(inverse, weights=daf * daf, minlength=cells.shape[1]),
    )


def window_f1_sums(results: Sequence[AnalysedPassage]) -> WindowF1Sums:
    """f1 and temperature sums per window of the passages counted in windows.

    A passage without an f1 (rejected by `estimate_f1`'s checks) adds nothing to the f1 sums;
    one without a temperature nothing to the temperature sums (`app.analysis.f1_window`).
    """
    by_window: dict[datetime, list[AnalysedPassage]] = defaultdict(list)
    for r in results:
        if r.counts_in_windows:
            by_window[r.window_start].append(r)
    columns = WindowF1Sums([], [], [], [], [], [], [])
    for start in sorted(by_window):
        rows = by_window[start]
        sums = f1_sums(
            [np.nan if r.f1_hz is None else r.f1_hz for r in rows],
            [np.nan if r.f1_standard_error_hz is None else r.f1_standard_error_hz for r in rows],
        )
        temperatures = [r.temperature_c for r in rows if r.temperature_c is not None]
        if not sums.n_estimates and not temperatures:
            continue
        columns.window_start.append(start)
        columns.f1_count.append(sums.n_estimates)
        columns.f1_sum_weight_per_hz2.append(sums.sum_weight_per_hz2)
        columns.f1_sum_weighted_per_hz.append(sums.sum_weighted_per_hz)
        columns.f1_sum_weighted_sq.append(sums.sum_weighted_sq)
        columns.temperature_count.append(len(temperatures))
        columns.temperature_sum_c.append(float(sum(temperatures)))
    return columns


def _passage_result(r: Result) -> PassageResult:
    if isinstance(r, HeldPassage):
        return PassageResult(
            r.passage_id,
            None,
            None,
            None,
            None,
            r.f1_hz,
            r.f1_standard_error_hz,
            r.f1_quality_db,
            r.f1_reason,
            PassageStatus.AWAITING_F1.value,
        )
    return PassageResult(
        r.passage_id,
        r.velocity_bin,
        r.vehicle_class,
        r.window_start,
        r.filter_span_samples,
        r.f1_hz,
        r.f1_standard_error_hz,
        r.f1_quality_db,
        r.f1_reason,
        daf_reason=r.daf_reason,
    )


def _record_results(
    session: Session,
    results: Sequence[Result],
    layouts: dict[int, SensorLayout],
    token: str,
    now: datetime,
    cache: WorkerCache,
) -> list[int]:
    # A batch that may fix a bridge's estimated f1 updates its row: lock exclusively then.
    estimating = {r.bridge_id for r in results if isinstance(r, HeldPassage)}
    states = share_bridges(session, {r.bridge_id for r in results}, exclusive=bool(estimating))
    mine = finish_passages(session, [_passage_result(r) for r in results], token, now)
    written = [r.passage_id for r in results if r.passage_id in mine]
    # The estimate of a bridge that held passages may now be stable; if so, the passages held
    # for it go back to the queue, to be processed in full with it.
    for bridge_id in sorted(
        {r.bridge_id for r in results if isinstance(r, HeldPassage) and r.passage_id in mine}
    ):
        settle_f1_estimate(session, bridge_id, now, f1_in_use_hz=states[bridge_id].f1_hz)
    processed = [r for r in results if isinstance(r, AnalysedPassage) and r.passage_id in mine]
    if not processed:
        return written
    by_bridge: dict[int, list[AnalysedPassage]] = defaultdict(list)
    for r in processed:
        by_bridge[r.bridge_id].append(r)
    # DAF rows first, all bridges in one statement: they take no lock another writer
    # waits for, so the window locks below are held for as short a time as possible.
    insert_dafs(
        session,
        np.repeat([r.passage_id for r in processed], [len(r.sensor_ids) for r in processed]),
        np.concatenate([r.sensor_ids for r in processed]),
        np.concatenate([r.dafs for r in processed]),
    )
    for bridge_id in sorted(by_bridge):
        rows = by_bridge[bridge_id]
        windows: dict[tuple[datetime, datetime], int] = defaultdict(int)
        for r in rows:
            windows[(r.window_start, r.window_end)] += int(r.counts_in_windows)
        upsert_windows(session, bridge_id, [(s, e, n) for (s, e), n in windows.items()], now)
        add_to_window_f1_sums(session, bridge_id, window_f1_sums(rows))
        add_to_accumulators(session, bridge_id, window_cells(rows))
        refresh_for_state(
            session, states[bridge_id], layouts[bridge_id], [s for s, _ in windows], now, cache.bins
        )
    return written


def record_batch(
    session: Session,
    analysed: Sequence[Result],
    failures: Sequence[Failure],
    *,
    token: str,
    now: datetime,
    max_attempts: int,
    cache: WorkerCache,
) -> list[int]:
    """Store a batch's results and failures in the caller's transaction; return the ids written.

    A passage no longer held by this worker (its lease ran out and another worker took
    it) is left alone: its results are dropped rather than counted twice.
    """
    written: list[int] = []
    if analysed:
        layouts = sensor_layouts(session, {r.bridge_id for r in analysed}, cache)
        written = _record_results(session, analysed, layouts, token, now, cache)
    for failure in failures:
        release_failed(session, failure.passage_id, token, failure.error, max_attempts)
    return written
