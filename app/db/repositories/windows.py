"""Window rows, their accumulators and their stored damage index.

Locking order, for every writer: bridge row -> passage rows (by id) -> window rows (by
start). Workers share the bridge row; a baseline activation or a re-processing takes it
exclusively (`lock_bridge_and_windows`). A window's accumulators and DI are written only
by a holder of the window's row lock, which serialises its updates.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, NamedTuple, cast

import numpy as np
import orjson
from sqlalchemy import (
    BigInteger,
    ColumnElement,
    Integer,
    Select,
    Table,
    Text,
    bindparam,
    delete,
    func,
    literal_column,
    null,
    select,
    text,
    update,
)
from sqlalchemy import cast as sql_cast
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import InstrumentedAttribute, Session

from app.db.base import UTCDateTime
from app.db.models import Bridge, DamageWindow, WindowAccumulator
from app.db.repositories.arrays import (
    Float8Array,
    Int4Array,
    Int8Array,
    fetch_column_chunks,
    fetch_columns,
    fetch_tuples_binary,
    is_postgresql,
    sqlite_epoch_us,
)


@dataclass(frozen=True)
class BridgeState:
    """What a worker's write needs of a bridge row, read under the workers' share lock.

    ``version`` is PostgreSQL's row version (``xmin``): it changes with every update of
    the row, and anything that changes the active baseline's bins updates the row too
    (see `app.db.repositories.baselines.replace_bins`), so it keys a cache of the bins.
    None on SQLite, which has no row versions; nothing is cached there.
    """

    bridge_id: int
    active_baseline_id: int | None
    min_passages_per_bin: int
    min_dynamic_increment: float
    window_s: int
    version: int | None
    f1_hz: float | None = None  # None while the bridge estimates its f1 (f1_source 'estimating')


@dataclass(frozen=True)
class CellArrays:
    """A batch's sums per (window, vehicle class, sensor, velocity bin) cell, as columns.

    Windows and classes are given once each (``window_starts``, ``vehicle_classes``) and
    referred to by index, so that a few hundred cells do not carry a few hundred datetimes.
    """

    window_starts: list[datetime]
    vehicle_classes: list[str]
    window_index: np.ndarray  # int, into window_starts
    class_index: np.ndarray  # int, into vehicle_classes
    sensor_id: np.ndarray
    velocity_bin: np.ndarray
    count: np.ndarray
    sum_daf: np.ndarray
    sum_sq_daf: np.ndarray

    def __len__(self) -> int:
        return len(self.sensor_id)


_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_US = timedelta(microseconds=1)


def _insert(session: Session) -> Any:
    return postgresql.insert if is_postgresql(session) else sqlite.insert


# ``SET LOCAL synchronous_commit = off`` as a value, to ride along in a worker's first
# statement instead of costing a round trip. A worker's transactions hold only what can
# be rebuilt: a claim (lost, the passage is claimed again) or a batch's derived rows and
# its passages' status (lost, the passages are processed again after their lease). A
# server crash can lose the last few hundred ms of them, never half of one, while a
# commit no longer waits for the WAL flush (6 ms on this machine's disk, measured),
# which for a batch's write is time spent holding its windows' locks.
ASYNC_COMMIT = func.set_config("synchronous_commit", "off", True)


def share_bridges(
    session: Session, bridge_ids: Iterable[int], *, exclusive: bool = False
) -> dict[int, BridgeState]:
    """Hold the bridges' rows in share mode for this transaction (workers' first lock).

    Every writer locks in one order, bridge -> passages -> windows: workers share the
    bridge row, while a baseline activation or a re-processing takes it exclusively,
    so they serialise against workers instead of deadlocking with them (the foreign
    key checks of a worker's inserts would otherwise take the bridge row last).
    The row read here is the latest committed one (a locking read waits for, then
    sees, a concurrent activation), so its active baseline is the one to use.
    On PostgreSQL the same statement makes the transaction commit asynchronously
    (`ASYNC_COMMIT`).

    ``exclusive`` takes the rows FOR NO KEY UPDATE instead (still in id order), for a batch
    that may fix a bridge's estimated f1: that write updates the bridge row, and two workers
    that both held it in share mode would deadlock upgrading. Only batches holding passages
    of a bridge that is still estimating its f1 ask for it (its first few dozen passages).
    """
    rows = session.execute(
        _share_bridges_statement(is_postgresql(session), exclusive), {"bridge_ids": sorted(set(bridge_ids))}
    ).all()
    return {row[0]: BridgeState(*row[:7]) for row in rows}


#: PostgreSQL's row version of the one table a statement reads.
_XMIN: ColumnElement[int] = literal_column("CAST(CAST(xmin AS text) AS bigint)", type_=BigInteger)


@functools.cache
def _share_bridges_statement(postgres: bool, exclusive: bool) -> Select[*tuple[Any, ...]]:
    """`share_bridges`' statement, built once (every batch a worker writes runs it first)."""
    b = cast(Table, Bridge.__table__).c
    version = _XMIN if postgres else null()
    return (
        select(
            b.id,
            b.active_baseline_id,
            b.min_passages_per_bin,
            b.min_dynamic_increment,
            b.window_s,
            version,
            b.f1_hz,
            *([ASYNC_COMMIT] if postgres else []),
        )
        .where(b.id.in_(bindparam("bridge_ids", expanding=True)))
        .order_by(b.id)
        .with_for_update(read=not exclusive, key_share=exclusive)
    )


def lock_bridge_and_windows(session: Session, bridge_id: int) -> list[datetime]:
    """Lock the bridge row against workers, then all its windows in key order; return their starts.

    FOR NO KEY UPDATE, not FOR UPDATE: it excludes the workers' share lock but not the
    key-share lock that every passage insert's foreign-key check takes, so ingestion
    goes on while a baseline is activated.
    """
    session.execute(select(Bridge.id).where(Bridge.id == bridge_id).with_for_update(key_share=True)).all()
    return list(
        session.scalars(
            select(DamageWindow.window_start)
            .where(DamageWindow.bridge_id == bridge_id)
            .order_by(DamageWindow.window_start)
            .with_for_update()
        )
    )


# ORDER BY: the rows are inserted, or locked and updated, in this order.
_UPSERT_WINDOWS_PG = text("""
    INSERT INTO damage_windows
        (bridge_id, window_start, window_end, n_passages, di_by_group_percent, n_bins, n_cells, updated_at)
    SELECT :bridge_id, s, e, n, CAST('{}' AS json), 0, 0, :now
    FROM unnest(CAST(:starts AS timestamptz[]), CAST(:ends AS timestamptz[]), CAST(:added AS integer[]))
        AS v(s, e, n)
    ORDER BY s
    ON CONFLICT (bridge_id, window_start) DO UPDATE SET
        n_passages = damage_windows.n_passages + excluded.n_passages, updated_at = excluded.updated_at
""")


def upsert_windows(
    session: Session,
    bridge_id: int,
    windows: Sequence[tuple[datetime, datetime, int]],
    now: datetime,
) -> None:
    """Create missing window rows, lock all of them in key order, add passages to their counts.

    ``windows``: (start, end, passages to add). One INSERT ... ON CONFLICT DO UPDATE
    does all three: rows are taken in the order of its input, which is sorted by
    start, and taking window locks in one global order is what keeps two workers that
    touch the same windows from deadlocking; the conflict clause makes the creation
    race-free when both create the same window (the second waits, then adds).
    """
    if not windows:
        return
    if is_postgresql(session):
        ordered = sorted(windows)
        session.execute(
            _UPSERT_WINDOWS_PG,
            {
                "bridge_id": bridge_id,
                "now": now,
                "starts": [w[0] for w in ordered],
                "ends": [w[1] for w in ordered],
                "added": [w[2] for w in ordered],
            },
        )
        return
    rows = [
        {
            "bridge_id": bridge_id,
            "window_start": start,
            "window_end": end,
            "n_passages": added,
            "di_by_group_percent": {},
            "n_bins": 0,
            "n_cells": 0,
            "updated_at": now,
        }
        for start, end, added in sorted(windows)
    ]
    stmt = _insert(session)(DamageWindow).values(rows)
    stmt = stmt.on_conflict_do_update(
        index_elements=["bridge_id", "window_start"],
        set_={
            "n_passages": DamageWindow.n_passages + stmt.excluded.n_passages,
            "updated_at": stmt.excluded.updated_at,
        },
    )
    session.execute(stmt)


_UPSERT_ACCUMULATORS_PG = text("""
    INSERT INTO window_accumulators
        (bridge_id, window_start, vehicle_class, sensor_id, velocity_bin, count, sum_daf, sum_sq_daf)
    SELECT :bridge_id, (CAST(:window_starts AS timestamptz[]))[w + 1],
           (CAST(:vehicle_classes AS varchar[]))[c + 1], s, b, n, t, t2
    FROM unnest(
        CAST(:window_index AS integer[]), CAST(:class_index AS integer[]),
        CAST(:sensor_id AS integer[]), CAST(:velocity_bin AS integer[]), CAST(:count AS integer[]),
        CAST(:sum_daf AS double precision[]), CAST(:sum_sq_daf AS double precision[])
    ) AS v(w, c, s, b, n, t, t2)
    ON CONFLICT (bridge_id, window_start, vehicle_class, sensor_id, velocity_bin) DO UPDATE SET
        count = window_accumulators.count + excluded.count,
        sum_daf = window_accumulators.sum_daf + excluded.sum_daf,
        sum_sq_daf = window_accumulators.sum_sq_daf + excluded.sum_sq_daf
""")


def add_to_accumulators(session: Session, bridge_id: int, cells: CellArrays) -> None:
    """Add a batch's sums to the stored accumulators (upsert); the caller holds the window locks."""
    if not len(cells):
        return
    if is_postgresql(session):
        # One statement over arrays: a batch touches a few hundred cells, and one
        # upsert per cell (even pipelined) is the worker's largest cost.
        session.execute(
            _UPSERT_ACCUMULATORS_PG,
            {
                "bridge_id": bridge_id,
                "window_starts": cells.window_starts,
                "vehicle_classes": cells.vehicle_classes,
                "window_index": Int4Array(cells.window_index),
                "class_index": Int4Array(cells.class_index),
                "sensor_id": Int4Array(cells.sensor_id),
                "velocity_bin": Int4Array(cells.velocity_bin),
                "count": Int4Array(cells.count),
                "sum_daf": Float8Array(cells.sum_daf),
                "sum_sq_daf": Float8Array(cells.sum_sq_daf),
            },
        )
        return
    starts, classes = cells.window_starts, cells.vehicle_classes
    rows = [
        {
            "bridge_id": bridge_id,
            "window_start": starts[w],
            "vehicle_class": classes[c],
            "sensor_id": s,
            "velocity_bin": b,
            "count": n,
            "sum_daf": t,
            "sum_sq_daf": t2,
        }
        for w, c, s, b, n, t, t2 in zip(
            cells.window_index.tolist(),
            cells.class_index.tolist(),
            cells.sensor_id.tolist(),
            cells.velocity_bin.tolist(),
            cells.count.tolist(),
            cells.sum_daf.tolist(),
            cells.sum_sq_daf.tolist(),
            strict=True,
        )
    ]
    stmt = sqlite.insert(WindowAccumulator)
    stmt = stmt.on_conflict_do_update(
        index_elements=["bridge_id", "window_start", "vehicle_class", "sensor_id", "velocity_bin"],
        set_={
            "count": WindowAccumulator.count + stmt.excluded.count,
            "sum_daf": WindowAccumulator.sum_daf + stmt.excluded.sum_daf,
            "sum_sq_daf": WindowAccumulator.sum_sq_daf + stmt.excluded.sum_sq_daf,
        },
    )
    session.execute(stmt, rows)


@dataclass(frozen=True)
class AccumulatorArrays:
    """Accumulator rows of one vehicle class as columns, one entry per (window, sensor, bin)."""

    window_start_us: np.ndarray  # int64, microseconds since the Unix epoch (UTC)
    sensor_id: np.ndarray  # int64
    velocity_bin: np.ndarray  # int64
    count: np.ndarray  # int64
    sum_daf: np.ndarray  # float64


# A cell's sensor and bin travel as one int8 key (sensor_id * 2^32 + velocity_bin): one value
# fewer to pack per row, and packing is most of what the server spends on a year's read
# (bench_damage_index's activation: 175.8 and 196.0 ms with two int4 values, 131.1 and 122.0
# ms with the key).
_CELL_KEY_SHIFT = 2**32
_ACCUMULATORS_PG = (
    "SELECT CAST(window_start AS timestamptz),"
    f" CAST(sensor_id AS bigint) * {_CELL_KEY_SHIFT} + velocity_bin,"
    " CAST(count AS integer), CAST(sum_daf AS double precision)"
    " FROM window_accumulators"
    " WHERE bridge_id = %(bridge_id)s AND vehicle_class = %(vehicle_class)s"
)
_ACCUMULATOR_KINDS = ("timestamp_us", "int8", "int4", "float8")


def _accumulators(columns: Sequence[np.ndarray]) -> AccumulatorArrays:
    window_us, cell_key, count, sum_daf = columns
    # Velocity bins may be negative in principle: round the key to its nearest sensor.
    sensor_id = (cell_key + _CELL_KEY_SHIFT // 2) // _CELL_KEY_SHIFT
    return AccumulatorArrays(window_us, sensor_id, cell_key - sensor_id * _CELL_KEY_SHIFT, count, sum_daf)


def accumulator_arrays(
    session: Session, bridge_id: int, vehicle_class: str, window_starts: Sequence[datetime] | None
) -> AccumulatorArrays:
    """Accumulators of one class, for the given windows (all windows when None), as numpy columns.

    One query, no Python object per row: a year of windows is ~10^5 rows, read on every
    baseline activation (see `app.db.repositories.arrays`).
    """
    params: dict[str, object] = {"bridge_id": bridge_id, "vehicle_class": vehicle_class}
    pg_sql = _ACCUMULATORS_PG
    a = WindowAccumulator
    portable = _portable_accumulators(bridge_id, vehicle_class)
    if window_starts is not None:
        if not window_starts:
            empty = np.empty(0, dtype=np.int64)
            return AccumulatorArrays(empty, empty, empty, empty, np.empty(0))
        # The range as well as the list: with no statistics yet (a new table, or one analysed
        # while empty) the planner would rather filter a list on the index's second column than
        # search it, and read every window of the bridge for each batch; a range on that column
        # always bounds the index scan. Same rows.
        pg_sql += (
            " AND window_start = ANY(%(window_starts)s)"
            " AND window_start BETWEEN %(first_window)s AND %(last_window)s"
        )
        params.update(
            window_starts=list(window_starts), first_window=min(window_starts), last_window=max(window_starts)
        )
        portable = portable.where(a.window_start.in_(list(window_starts)))
    return _accumulators(fetch_columns(session, pg_sql, portable, _ACCUMULATOR_KINDS, params))


def accumulator_array_chunks(
    session: Session, bridge_id: int, vehicle_class: str, start_ranges: Sequence[tuple[datetime, datetime]]
) -> Iterator[tuple[int, AccumulatorArrays]]:
    """`accumulator_arrays` of the windows starting in each [first, last] range, as (range's
    position, arrays), in the order the ranges are read.

    One query on PostgreSQL (`fetch_column_chunks`): the server may read the ranges in
    parallel, and the caller's work on one overlaps the server's reading of the next.
    """
    a = WindowAccumulator
    pg_sql = _ACCUMULATORS_PG + " AND window_start >= %(first)s AND window_start <= %(last)s"
    base = {"bridge_id": bridge_id, "vehicle_class": vehicle_class}
    portables = [
        _portable_accumulators(bridge_id, vehicle_class).where(
            a.window_start >= first, a.window_start <= last
        )
        for first, last in start_ranges
    ]
    params = [{**base, "first": first, "last": last} for first, last in start_ranges]
    for i, columns in fetch_column_chunks(session, pg_sql, portables, _ACCUMULATOR_KINDS, params):
        yield i, _accumulators(columns)


def _portable_accumulators(bridge_id: int, vehicle_class: str) -> Select[Any, int, int, float]:
    a = WindowAccumulator
    start_us = sqlite_epoch_us(a.window_start)
    return select(start_us, a.sensor_id * _CELL_KEY_SHIFT + a.velocity_bin, a.count, a.sum_daf).where(
        a.bridge_id == bridge_id, a.vehicle_class == vehicle_class
    )


# The groups' DI and scores go as JSON arrays, matched to the other columns by position.
_STORE_DI_PG = text("""
    UPDATE damage_windows AS w SET
        baseline_id = :baseline_id, di_percent = NULLIF(v.di, 'NaN'), di_by_group_percent = g.groups,
        n_bins = v.n_bins, n_cells = v.n_cells, coverage = NULLIF(v.coverage, 'NaN'),
        damage_score = NULLIF(v.score, 'NaN'), damage_score_p_value = NULLIF(v.p_value, 'NaN'),
        damage_score_by_group = NULLIF(CAST(sg.scores AS text), 'null')::json,
        damage_score_n_cells = v.score_cells,
        di_noise_floor_percent = NULLIF(v.floor, 'NaN'), updated_at = :now
    FROM unnest(
        CAST(:window_start_us AS bigint[]), CAST(:di_percent AS double precision[]),
        CAST(:n_bins AS integer[]), CAST(:n_cells AS integer[]), CAST(:coverage AS double precision[]),
        CAST(:damage_score AS double precision[]), CAST(:p_value AS double precision[]),
        CAST(:score_cells AS integer[]), CAST(:floor AS double precision[])
    ) WITH ORDINALITY AS v(window_start_us, di, n_bins, n_cells, coverage, score, p_value, score_cells, floor, k)
    JOIN json_array_elements(CAST(:di_by_group_percent AS json)) WITH ORDINALITY AS g(groups, k) USING (k)
    JOIN json_array_elements(CAST(:score_by_group AS json)) WITH ORDINALITY AS sg(scores, k) USING (k)
    WHERE w.bridge_id = :bridge_id
        AND w.window_start = TIMESTAMPTZ 'epoch' + v.window_start_us * INTERVAL '1 microsecond'
""")


@dataclass(frozen=True)
class WindowDi:
    """The stored DI columns of some windows of one bridge, one list entry per window."""

    window_start: list[datetime]
    di_percent: list[float | None]
    di_by_group_percent: list[dict[str, float | None]]
    n_bins: list[int]
    n_cells: list[int]
    coverage: list[float | None]
    damage_score: list[float | None]
    damage_score_p_value: list[float | None]
    damage_score_by_group: list[dict[str, float | None] | None]
    damage_score_n_cells: list[int]
    di_noise_floor_percent: list[float | None]


def _nan_for_none(values: Sequence[float | None]) -> Float8Array:
    return Float8Array([np.nan if v is None else v for v in values])


def store_window_di(
    session: Session, bridge_id: int, baseline_id: int | None, values: WindowDi, now: datetime
) -> None:
    """Write the DI of many windows of a bridge: one UPDATE ... FROM unnest on PostgreSQL."""
    if not values.window_start:
        return
    if is_postgresql(session):
        session.execute(
            _STORE_DI_PG,
            {
                "bridge_id": bridge_id,
                "baseline_id": baseline_id,
                "now": now,
                "window_start_us": Int8Array([(s - _EPOCH) // _US for s in values.window_start]),
                "di_percent": Float8Array([np.nan if v is None else v for v in values.di_percent]),
                "di_by_group_percent": json.dumps(values.di_by_group_percent),
                "n_bins": Int4Array(values.n_bins),
                "n_cells": Int4Array(values.n_cells),
                "coverage": _nan_for_none(values.coverage),
                "damage_score": _nan_for_none(values.damage_score),
                "p_value": _nan_for_none(values.damage_score_p_value),
                "score_by_group": json.dumps(values.damage_score_by_group),
                "score_cells": Int4Array(values.damage_score_n_cells),
                "floor": _nan_for_none(values.di_noise_floor_percent),
            },
        )
        return
    table = cast(Table, DamageWindow.__table__)
    w = table.c
    stmt = (
        update(table)
        .where(w.bridge_id == bridge_id, w.window_start == bindparam("start"))
        .values(
            baseline_id=baseline_id,
            di_percent=bindparam("di"),
            di_by_group_percent=bindparam("groups", type_=w.di_by_group_percent.type),
            n_bins=bindparam("nb"),
            n_cells=bindparam("nc"),
            coverage=bindparam("cov"),
            damage_score=bindparam("score"),
            damage_score_p_value=bindparam("p"),
            damage_score_by_group=bindparam("score_groups", type_=w.damage_score_by_group.type),
            damage_score_n_cells=bindparam("score_cells"),
            di_noise_floor_percent=bindparam("floor"),
            updated_at=now,
        )
    )
    session.execute(
        stmt,
        [
            {
                "start": s,
                "di": d,
                "groups": g,
                "nb": nb,
                "nc": nc,
                "cov": cov,
                "score": score,
                "p": p,
                "score_groups": sg,
                "score_cells": sc,
                "floor": floor,
            }
            for s, d, g, nb, nc, cov, score, p, sg, sc, floor in zip(
                values.window_start,
                values.di_percent,
                values.di_by_group_percent,
                values.n_bins,
                values.n_cells,
                values.coverage,
                values.damage_score,
                values.damage_score_p_value,
                values.damage_score_by_group,
                values.damage_score_n_cells,
                values.di_noise_floor_percent,
                strict=True,
            )
        ],
    )


@dataclass(frozen=True)
class WindowF1Sums:
    """What a batch adds to some windows' f1 and temperature sums, one list entry per window."""

    window_start: list[datetime]
    f1_count: list[int]
    f1_sum_weight_per_hz2: list[float]
    f1_sum_weighted_per_hz: list[float]
    f1_sum_weighted_sq: list[float]
    temperature_count: list[int]
    temperature_sum_c: list[float]


_ADD_F1_SUMS_PG = text("""
    UPDATE damage_windows AS w SET
        f1_count = w.f1_count + v.n, f1_sum_weight_per_hz2 = w.f1_sum_weight_per_hz2 + v.sw,
        f1_sum_weighted_per_hz = w.f1_sum_weighted_per_hz + v.swf,
        f1_sum_weighted_sq = w.f1_sum_weighted_sq + v.swff,
        temperature_count = w.temperature_count + v.nt, temperature_sum_c = w.temperature_sum_c + v.st
    FROM unnest(
        CAST(:window_start AS timestamptz[]), CAST(:n AS integer[]), CAST(:sw AS double precision[]),
        CAST(:swf AS double precision[]), CAST(:swff AS double precision[]), CAST(:nt AS integer[]),
        CAST(:st AS double precision[])
    ) AS v(s, n, sw, swf, swff, nt, st)
    WHERE w.bridge_id = :bridge_id AND w.window_start = v.s
""")


def add_to_window_f1_sums(session: Session, bridge_id: int, sums: WindowF1Sums) -> None:
    """Add a batch's f1 and temperature sums to existing windows; the caller holds their locks.

    Called after `upsert_windows` in the same transaction (the rows exist and are locked).
    """
    if not sums.window_start:
        return
    if is_postgresql(session):
        session.execute(
            _ADD_F1_SUMS_PG,
            {
                "bridge_id": bridge_id,
                "window_start": sums.window_start,
                "n": Int4Array(sums.f1_count),
                "sw": Float8Array(sums.f1_sum_weight_per_hz2),
                "swf": Float8Array(sums.f1_sum_weighted_per_hz),
                "swff": Float8Array(sums.f1_sum_weighted_sq),
                "nt": Int4Array(sums.temperature_count),
                "st": Float8Array(sums.temperature_sum_c),
            },
        )
        return
    table = cast(Table, DamageWindow.__table__)
    w = table.c
    stmt = (
        update(table)
        .where(w.bridge_id == bridge_id, w.window_start == bindparam("start"))
        .values(
            f1_count=w.f1_count + bindparam("n"),
            f1_sum_weight_per_hz2=w.f1_sum_weight_per_hz2 + bindparam("sw"),
            f1_sum_weighted_per_hz=w.f1_sum_weighted_per_hz + bindparam("swf"),
            f1_sum_weighted_sq=w.f1_sum_weighted_sq + bindparam("swff"),
            temperature_count=w.temperature_count + bindparam("nt"),
            temperature_sum_c=w.temperature_sum_c + bindparam("st"),
        )
    )
    session.execute(
        stmt,
        [
            {"start": s, "n": n, "sw": sw, "swf": swf, "swff": swff, "nt": nt, "st": st}
            for s, n, sw, swf, swff, nt, st in zip(
                sums.window_start,
                sums.f1_count,
                sums.f1_sum_weight_per_hz2,
                sums.f1_sum_weighted_per_hz,
                sums.f1_sum_weighted_sq,
                sums.temperature_count,
                sums.temperature_sum_c,
                strict=True,
            )
        ],
    )


def window_starts_of(session: Session, bridge_id: int) -> list[datetime]:
    """Starts of all of a bridge's windows, in order."""
    return list(
        session.scalars(
            select(DamageWindow.window_start)
            .where(DamageWindow.bridge_id == bridge_id)
            .order_by(DamageWindow.window_start)
        )
    )


class StoredWindows(NamedTuple):
    """The stored columns of a run of windows that their API views read: one sequence per
    column, oldest window first.

    Columns, not a row object per window: a page is a year of windows, and the view derives
    its f1 and mean temperature column-wise (`app.services.views.window_views`). The f1 and
    temperature sums read 0 where a window predates them (null in the table).
    """

    window_start: Sequence[datetime]
    window_end: Sequence[datetime]
    di_percent: Sequence[float | None]
    di_by_group_percent: Sequence[dict[str, float | None] | None]
    n_passages: Sequence[int]
    n_bins: Sequence[int]
    n_cells: Sequence[int]
    coverage: Sequence[float | None]
    baseline_id: Sequence[int | None]
    di_noise_floor_percent: Sequence[float | None]
    damage_score: Sequence[float | None]
    damage_score_p_value: Sequence[float | None]
    damage_score_by_group: Sequence[dict[str, float | None] | None]
    f1_count: Sequence[int]
    f1_sum_weight_per_hz2: Sequence[float]
    f1_sum_weighted_per_hz: Sequence[float]
    f1_sum_weighted_sq: Sequence[float]
    temperature_count: Sequence[int]
    temperature_sum_c: Sequence[float]

    @property
    def n_windows(self) -> int:
        return len(self.window_start)

    def first(self, n: int) -> StoredWindows:
        """The first ``n`` windows (these same columns when there are no more)."""
        if n >= self.n_windows:
            return self
        return StoredWindows._make(column[:n] for column in self)


_JSON_FIELDS = frozenset({"di_by_group_percent", "damage_score_by_group"})
_SUM_FIELDS = frozenset(
    {
        "f1_count",
        "f1_sum_weight_per_hz2",
        "f1_sum_weighted_per_hz",
        "f1_sum_weighted_sq",
        "temperature_count",
        "temperature_sum_c",
    }
)


def _stored_window_column(name: str) -> ColumnElement[Any]:
    # The JSON columns come as text and orjson parses them: the driver's JSON loader costs more
    # per value, through its own Python layers (a year's page holds 730 of them).
    column = cast(Table, DamageWindow.__table__).c[name]
    if name in _JSON_FIELDS:
        return sql_cast(column, Text).label(name)
    if name in _SUM_FIELDS:
        return func.coalesce(column, 0).label(name)
    return column


_STORED_WINDOW_COLUMNS = tuple(_stored_window_column(name) for name in StoredWindows._fields)
_JSON_INDEXES = tuple(i for i, name in enumerate(StoredWindows._fields) if name in _JSON_FIELDS)


def _stored_windows(rows: Sequence[Sequence[Any]]) -> StoredWindows:
    if not rows:
        return StoredWindows._make(() for _ in StoredWindows._fields)
    columns: list[Sequence[Any]] = list(zip(*rows, strict=True))
    for i in _JSON_INDEXES:
        columns[i] = [None if text is None else orjson.loads(text) for text in columns[i]]
    return StoredWindows._make(columns)


@dataclass(frozen=True)
class WindowRange:
    """A bridge's windows overlapping [start, end) by start (with ``from_start``, those starting
    at or after ``start``), oldest first, at most ``limit`` of them: what one page reads."""

    bridge_id: int
    start: datetime | None
    end: datetime | None
    limit: int
    from_start: bool = False


def windows_between(session: Session, rows: WindowRange) -> StoredWindows:
    """The range's windows (`WindowRange`: overlapping [start, end) by start, or with
    ``from_start`` starting at or after ``start``), oldest first.

    The columns a view needs, not ORM objects: a page is up to a year of windows, and
    building and tracking an ORM object per row was half the cost of GET damage-index.
    On PostgreSQL the rows come in the binary protocol straight from the driver: SQLAlchemy's
    per-value result processing and the text protocol's parsing were half of what was left.
    """
    return _stored_windows(_range_rows(session, _windows_statement, rows))


def _range_rows(
    session: Session, statement_for: Callable[[bool, bool, bool], Select[Any]], rows: WindowRange
) -> Sequence[Sequence[Any]]:
    """`statement_for`'s statement for the range's bounds, run for the range."""
    stmt = statement_for(rows.start is not None, rows.from_start, rows.end is not None)
    params = {"bridge_id": rows.bridge_id, "start": rows.start, "end": rows.end, "limit": rows.limit}
    if is_postgresql(session):
        return fetch_tuples_binary(session, stmt, params)
    return session.execute(stmt, params).all()


@functools.cache
def _windows_statement(has_start: bool, from_start: bool, has_end: bool) -> Select[Any]:
    """`windows_between`'s query for the bounds given, built once."""
    w = DamageWindow
    stmt = select(*_STORED_WINDOW_COLUMNS).where(w.bridge_id == bindparam("bridge_id"))
    if has_start:
        start = bindparam("start", type_=UTCDateTime())
        stmt = stmt.where(w.window_start >= start if from_start else w.window_end > start)
    if has_end:
        stmt = stmt.where(w.window_start < bindparam("end", type_=UTCDateTime()))
    return stmt.order_by(w.window_start).limit(bindparam("limit", type_=Integer()))


#: A window row's version: PostgreSQL's ``xmin`` (the transaction that wrote the row as it
#: now stands: every UPDATE writes a new row version, whichever writer and column) with
#: ``updated_at`` beside it (microseconds since the epoch), so that a 32-bit transaction id
#: that wrapped around, or a database restored under a running process, cannot pass for a
#: version already seen.
WindowVersion = tuple[int, int]


def window_versions(session: Session, rows: WindowRange) -> list[tuple[datetime, int, WindowVersion]] | None:
    """(start, start as microseconds since the epoch, version) of the range's windows, oldest
    first; None on SQLite, which has no row versions.

    A few integers a window: what a reader needs to tell whether a view it made of a window
    earlier still stands, without fetching the window (integers, not datetimes, as keys: a
    datetime is hashed anew for every new object, 365 of them a page).
    """
    if not is_postgresql(session):
        return None
    return [(row[0], row[1], (row[2], row[3])) for row in _range_rows(session, _versions_statement, rows)]


def windows_at(
    session: Session, bridge_id: int, starts: Sequence[datetime]
) -> tuple[StoredWindows, list[tuple[int, WindowVersion]]]:
    """The stored windows starting at `starts` (PostgreSQL), oldest first, and their (start in
    microseconds since the epoch, version).

    A window deleted meanwhile is absent; its caller compares the versions with those it
    expected, which also tells a window rewritten since it read them.
    """
    params = {"bridge_id": bridge_id, "starts": list(starts)}
    return _with_versions(fetch_tuples_binary(session, _windows_at_statement(), params))


def versioned_windows_between(
    session: Session, rows: WindowRange
) -> tuple[StoredWindows, list[tuple[int, WindowVersion]]]:
    """The range's windows (PostgreSQL) with each one's (start in microseconds since the epoch,
    version): one statement, one state of the bridge."""
    return _with_versions(_range_rows(session, _versioned_statement, rows))


def _with_versions(
    rows: Sequence[Sequence[Any]],
) -> tuple[StoredWindows, list[tuple[int, WindowVersion]]]:
    n_columns = len(StoredWindows._fields)
    versions = [(row[n_columns], (row[n_columns + 1], row[n_columns + 2])) for row in rows]
    return _stored_windows([row[:n_columns] for row in rows]), versions


def _epoch_us(column: ColumnElement[Any] | InstrumentedAttribute[Any]) -> ColumnElement[int]:
    # PostgreSQL's EXTRACT gives a numeric: exact to the microsecond.
    return sql_cast(func.extract("epoch", column) * 1_000_000, BigInteger)


#: (start in microseconds since the epoch, xmin, updated_at in microseconds since the epoch).
_VERSION_COLUMNS = (_epoch_us(DamageWindow.window_start), _XMIN, _epoch_us(DamageWindow.updated_at))


@functools.cache
def _versions_statement(has_start: bool, from_start: bool, has_end: bool) -> Select[*tuple[Any, ...]]:
    """`window_versions`' query: `windows_between`'s, with the versions for its columns."""
    statement = _windows_statement(has_start, from_start, has_end)
    return statement.with_only_columns(DamageWindow.window_start, *_VERSION_COLUMNS)


@functools.cache
def _versioned_statement(has_start: bool, from_start: bool, has_end: bool) -> Select[*tuple[Any, ...]]:
    statement = _windows_statement(has_start, from_start, has_end)
    return statement.add_columns(*_VERSION_COLUMNS)


@functools.cache
def _windows_at_statement() -> Select[*tuple[Any, ...]]:
    w = DamageWindow
    return (
        select(*_STORED_WINDOW_COLUMNS, *_VERSION_COLUMNS)
        .where(w.bridge_id == bindparam("bridge_id"))
        .where(w.window_start == func.any(bindparam("starts", type_=postgresql.ARRAY(UTCDateTime()))))
        .order_by(w.window_start)
    )


def delete_derived_windows(session: Session, bridge_id: int) -> None:
    session.execute(delete(WindowAccumulator).where(WindowAccumulator.bridge_id == bridge_id))
    session.execute(delete(DamageWindow).where(DamageWindow.bridge_id == bridge_id))


__all__ = [
    "AccumulatorArrays",
    "BridgeState",
    "CellArrays",
    "StoredWindows",
    "WindowDi",
    "WindowF1Sums",
    "WindowRange",
    "WindowVersion",
    "accumulator_array_chunks",
    "accumulator_arrays",
    "add_to_accumulators",
    "add_to_window_f1_sums",
    "delete_derived_windows",
    "lock_bridge_and_windows",
    "share_bridges",
    "store_window_di",
    "upsert_windows",
    "versioned_windows_between",
    "window_starts_of",
    "window_versions",
    "windows_at",
    "windows_between",
]


def pattern_sums(
    session: Session, bridge_id: int, start: datetime | None, end: datetime | None, vehicle_class: str
) -> dict[tuple[int, int], tuple[int, float, float]]:
    """(count, sum, sum of squares) of DAF per (sensor, bin) over windows starting in [start, end)."""
    stmt = (
        select(
            WindowAccumulator.sensor_id,
            WindowAccumulator.velocity_bin,
            func.sum(WindowAccumulator.count),
            func.sum(WindowAccumulator.sum_daf),
            func.sum(WindowAccumulator.sum_sq_daf),
        )
        .where(WindowAccumulator.bridge_id == bridge_id, WindowAccumulator.vehicle_class == vehicle_class)
        .group_by(WindowAccumulator.sensor_id, WindowAccumulator.velocity_bin)
    )
    if start is not None:
        stmt = stmt.where(WindowAccumulator.window_start >= start)
    if end is not None:
        stmt = stmt.where(WindowAccumulator.window_start < end)
    return {(int(s), int(b)): (int(n), float(t), float(t2)) for s, b, n, t, t2 in session.execute(stmt)}


def most_frequent_class(session: Session, bridge_id: int) -> str | None:
    return session.scalar(
        select(WindowAccumulator.vehicle_class)
        .where(WindowAccumulator.bridge_id == bridge_id)
        .group_by(WindowAccumulator.vehicle_class)
        .order_by(func.sum(WindowAccumulator.count).desc(), WindowAccumulator.vehicle_class)
        .limit(1)
    )
