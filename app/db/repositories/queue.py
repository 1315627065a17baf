"""The passage work queue: claim, finish, fail. PostgreSQL is the queue in production.

Claiming commits on its own, before any processing, so that the attempt is counted
even when the worker is killed mid-work: a passage that kills its worker still runs
out of attempts and is rejected instead of looping forever.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from string import Formatter
from typing import Any
from typing import cast as cast_type

from sqlalchemy import (
    ColumnElement,
    Integer,
    Interval,
    Select,
    String,
    Table,
    and_,
    bindparam,
    case,
    cast,
    func,
    literal,
    null,
    or_,
    select,
    text,
    update,
)
from sqlalchemy.orm import Session

from app.clock import utc_now
from app.db.base import UTCDateTime
from app.db.models import UNFINISHED_STATUSES, Bridge, Passage, PassageStatus, PassageTrace, Sensor
from app.db.repositories.arrays import fetch_rows_binary, is_postgresql
from app.db.repositories.windows import ASYNC_COMMIT

OUT_OF_ATTEMPTS = "gave up after {attempts} attempt(s); last error: {last_error}"
STOPPED_ALONE = "the worker processing this passage alone stopped before finishing (crash, kill or hang)"


def _claimable(now: ColumnElement[datetime]) -> ColumnElement[bool]:
    # Queued, or claimed by a worker whose lease ran out (it died or hung).
    return or_(Passage.status == PassageStatus.QUEUED, _orphaned(now))


def _orphaned(now: ColumnElement[datetime]) -> ColumnElement[bool]:
    """Claimed by a worker that stopped (killed, crashed, hung) before finishing."""
    p = cast_type(Table, Passage.__table__).c  # the table's columns: usable in a Core select too
    return and_(p.status == PassageStatus.PROCESSING, p.lease_expires_at < now)


def orphan_batch_size(session: Session, bridge_id: int | None) -> int | None:
    """How many to claim of the passages a stopped worker left, or None when there are none.

    A worker that dies mid-batch cannot say which passage killed it, so its passages come
    back in halves (the oldest orphan's last batch size, halved): a healthy passage shares
    fewer and fewer claims with the culprit, and only a passage that stops its worker while
    claimed alone is charged for it. Bisection needs log2(batch size) more stops before the
    culprit is alone; each healthy passage is charged at most once for a stop.
    """
    postgres = is_postgresql(session)
    params: dict[str, Any] = {} if postgres else {"now": utc_now()}
    if bridge_id is not None:
        params["only_bridge_id"] = bridge_id
    row = session.execute(_orphan_statement(postgres, bridge_id is not None), params).first()
    if row is None:
        return None
    return max(1, ((row[0] or 1) + 1) // 2)


@functools.cache
def _orphan_statement(postgres: bool, by_bridge: bool) -> Select[int | None]:
    """`orphan_batch_size`'s query, built once: it runs before every claim, and building and
    compiling it each time cost the worker more than the server took to run it."""
    now: ColumnElement[datetime] = func.now() if postgres else bindparam("now", type_=UTCDateTime())
    p = cast_type(Table, Passage.__table__).c
    query = select(p.claim_batch_size).where(_orphaned(now)).order_by(p.id).limit(1)
    if by_bridge:
        query = query.where(p.bridge_id == bindparam("only_bridge_id", type_=Integer()))
    return query


def _out_of_attempts_sql() -> ColumnElement[str]:
    """`OUT_OF_ATTEMPTS` as an SQL expression over the row's attempts and last error."""
    values = {
        "attempts": cast(Passage.attempts, String),
        "last_error": func.coalesce(Passage.last_error, "worker stopped mid-work"),
    }
    parts: list[ColumnElement[str]] = []
    for literal_text, name, _, _ in Formatter().parse(OUT_OF_ATTEMPTS):
        if literal_text:
            parts.append(literal(literal_text, String))
        if name:
            parts.append(values[name])
    expression = parts[0]
    for part in parts[1:]:
        expression = expression.concat(part)
    return func.substr(expression, 1, 2000)


@dataclass(frozen=True, slots=True)
class ClaimedTrace:
    """A claimed passage's trace row: the columns of `PassageTrace`, without an ORM instance.

    A transient `PassageTrace` stood here: its ORM instrumentation is paid per passage for an
    object nothing adds to a session; `_claimed` fills every column of the table (a column
    added there and not here fails the first claim).
    """

    passage_id: int
    sensor_codes: list[str]
    encoding: str
    step_microstrain: float | None
    strain_encoded: bytes


@dataclass(frozen=True)
class ClaimedPassage:
    """A claimed passage with what its analysis needs: its fields, its bridge's, its raw traces."""

    passage_id: int
    bridge_id: int
    measured_at: datetime
    speed_m_s: float
    axle_spacings_m: list[float]
    sampling_rate_hz: float
    n_samples: int
    multiple_presence: bool
    temperature_c: float | None
    f1_hz: float | None  # the bridge's, at claim time; None while it estimates its own
    span_m: float
    velocity_bin_m_s: float
    window_s: int
    prefilter_cutoff_hz: float | None  # the bridge's, None: no pre-filter
    trace: ClaimedTrace | None  # None: the raw traces are missing


_TRACE_COLUMNS = list(PassageTrace.__table__.c)


def _claimed(values: Mapping[Any, Any]) -> ClaimedPassage:
    trace = None
    if values["trace_passage_id"] is not None:
        # Every stored column, so that decoding stays in one function whatever the table holds.
        trace = ClaimedTrace(**{c.key: values[f"trace_{c.key}"] for c in _TRACE_COLUMNS})
    return ClaimedPassage(
        passage_id=values["id"],
        bridge_id=values["bridge_id"],
        measured_at=values["measured_at"],
        speed_m_s=values["speed_m_s"],
        axle_spacings_m=values["axle_spacings_m"],
        sampling_rate_hz=values["sampling_rate_hz"],
        n_samples=values["n_samples"],
        multiple_presence=values["multiple_presence"],
        temperature_c=values["temperature_c"],
        f1_hz=values["f1_hz"],
        span_m=values["span_m"],
        velocity_bin_m_s=values["velocity_bin_m_s"],
        window_s=values["window_s"],
        prefilter_cutoff_hz=values["prefilter_cutoff_hz"],
        trace=trace,
    )


def claim_and_load(
    session: Session,
    *,
    token: str,
    limit: int,
    lease_s: float,
    max_attempts: int,
    bridge_id: int | None = None,
) -> list[ClaimedPassage]:
    """Claim up to ``limit`` passages for the worker holding ``token`` and load them.

    Passages out of attempts are rejected by the same UPDATE instead of claimed. On
    PostgreSQL it is one statement: a locking subselect (``FOR UPDATE SKIP LOCKED``
    lets several workers claim at once without waiting on each other or claiming the
    same row), the UPDATE that counts the attempt, and, joined to what it returns,
    the bridges' settings and the raw traces. The lease is on the database's clock
    (one clock for every worker host). SQLite (one writer at a time) runs the UPDATE
    and then the load. Oldest first (by id), so a late passage is not starved.

    Passages left by a worker that stopped mid-batch come first, and only as many as
    `orphan_batch_size` says (bisection), so that only a passage that stops its worker while
    claimed alone is charged for it.
    """
    orphans = orphan_batch_size(session, bridge_id)
    if orphans is not None:
        claimed = _claim(session, token, min(limit, orphans), lease_s, max_attempts, bridge_id, True)
        if claimed:
            return claimed
        # Every orphan taken was out of attempts (now rejected): claim as usual.
    return _claim(session, token, limit, lease_s, max_attempts, bridge_id, False)


def _claim(
    session: Session,
    token: str,
    limit: int,
    lease_s: float,
    max_attempts: int,
    bridge_id: int | None,
    orphans_only: bool,
) -> list[ClaimedPassage]:
    postgres = is_postgresql(session)
    claim, load = _claim_statements(postgres, bridge_id is not None, orphans_only)
    params: dict[str, Any] = {"token": token, "limit": limit, "max_attempts": max_attempts}
    if bridge_id is not None:
        params["only_bridge_id"] = bridge_id
    if postgres:
        params["lease"] = timedelta(seconds=lease_s)
        return [_claimed(row) for row in fetch_rows_binary(session, load, params)]
    now = utc_now()
    params.update(now=now, lease_until=now + timedelta(seconds=lease_s))
    ids = [row.id for row in session.execute(claim, params) if row.status == PassageStatus.PROCESSING]
    if not ids:
        return []
    return [_claimed(row._mapping) for row in session.execute(load, {"ids": ids})]


@functools.cache
def _claim_statements(postgres: bool, by_bridge: bool, orphans_only: bool = False) -> tuple[Any, Any]:
    """The claim UPDATE and the statement that loads its passages, built once.

    PostgreSQL: the load wraps the UPDATE as a CTE (one statement); SQLite: it selects
    the claimed ids (``:ids``). Parameters: token, limit, max_attempts, only_bridge_id (when
    ``by_bridge``), and lease (PostgreSQL, an interval on the server's clock) or now and
    lease_until (SQLite, this process's clock, which is the only one there).
    """
    now: ColumnElement[datetime] = func.now() if postgres else bindparam("now", type_=UTCDateTime())
    lease_until: ColumnElement[datetime] = (
        func.now() + bindparam("lease", type_=Interval())
        if postgres
        else bindparam("lease_until", type_=UTCDateTime())
    )
    candidates = (
        select(Passage.id)
        .where(_orphaned(now) if orphans_only else _claimable(now))
        .order_by(Passage.id)
        .limit(bindparam("limit", type_=Integer()))
        .with_for_update(skip_locked=True)
    )
    if by_bridge:
        candidates = candidates.where(Passage.bridge_id == bindparam("only_bridge_id", type_=Integer()))
    exhausted = Passage.attempts >= bindparam("max_attempts", type_=Integer())
    # An orphan whose stopped worker held it with others is not charged for the stop (the
    # attempt counted at that claim is given back by not counting this one); alone, it is.
    shared_stop = and_(
        Passage.status == PassageStatus.PROCESSING, func.coalesce(Passage.claim_batch_size, 1) > 1
    )
    stopped_alone = and_(
        Passage.status == PassageStatus.PROCESSING, func.coalesce(Passage.claim_batch_size, 1) == 1
    )
    claim = (
        update(Passage)
        .where(Passage.id.in_(candidates.scalar_subquery()))
        .values(
            status=case((exhausted, PassageStatus.REJECTED.value), else_=PassageStatus.PROCESSING.value),
            attempts=case(
                (exhausted, Passage.attempts), (shared_stop, Passage.attempts), else_=Passage.attempts + 1
            ),
            claim_batch_size=case(
                (exhausted, Passage.claim_batch_size), else_=bindparam("limit", type_=Integer())
            ),
            claim_token=case((exhausted, null()), else_=bindparam("token", type_=String())),
            lease_expires_at=case((exhausted, null()), else_=lease_until),
            last_error=case(
                (exhausted, _out_of_attempts_sql()),
                (stopped_alone, literal(STOPPED_ALONE, String)),
                else_=Passage.last_error,
            ),
        )
        .returning(
            Passage.id,
            Passage.status,
            Passage.bridge_id,
            Passage.measured_at,
            Passage.speed_m_s,
            Passage.axle_spacings_m,
            Passage.sampling_rate_hz,
            Passage.n_samples,
            Passage.multiple_presence,
            Passage.temperature_c,
        )
    )
    trace_columns = [c.label(f"trace_{c.key}") for c in _TRACE_COLUMNS]
    bridge_columns = [
        Bridge.f1_hz,
        Bridge.span_m,
        Bridge.velocity_bin_m_s,
        Bridge.window_s,
        Bridge.prefilter_cutoff_hz,
    ]
    if postgres:
        claimed = claim.cte("claimed")
        load = (
            # ASYNC_COMMIT: the claim commits without waiting for the WAL flush (see there).
            select(claimed, *bridge_columns, *trace_columns, ASYNC_COMMIT.label("async_commit"))
            .join(Bridge, Bridge.id == claimed.c.bridge_id)
            .outerjoin(PassageTrace, PassageTrace.passage_id == claimed.c.id)
            .where(claimed.c.status == PassageStatus.PROCESSING)
            .order_by(claimed.c.id)
        )
        return claim, load
    load = (
        select(
            Passage.id,
            Passage.bridge_id,
            Passage.measured_at,
            Passage.speed_m_s,
            Passage.axle_spacings_m,
            Passage.sampling_rate_hz,
            Passage.n_samples,
            Passage.multiple_presence,
            Passage.temperature_c,
            *bridge_columns,
            *trace_columns,
        )
        .join(Bridge, Bridge.id == Passage.bridge_id)
        .outerjoin(PassageTrace, PassageTrace.passage_id == Passage.id)
        .where(Passage.id.in_(bindparam("ids", expanding=True)))
        .order_by(Passage.id)
    )
    return claim, load


def load_sensors(session: Session, bridge_ids: Iterable[int]) -> dict[int, list[tuple[int, str, str]]]:
    """(id, code, group) of each bridge's sensors, in the bridge's order."""
    result: dict[int, list[tuple[int, str, str]]] = {b: [] for b in bridge_ids}
    rows = session.execute(
        select(Sensor.bridge_id, Sensor.id, Sensor.code, Sensor.sensor_group)
        .where(Sensor.bridge_id.in_(list(result)))
        .order_by(Sensor.bridge_id, Sensor.position)
    )
    for bridge, sensor_id, code, group in rows:
        result[bridge].append((sensor_id, code, group))
    return result


_FINISH_PG = text(f"""
    WITH mine AS (
        SELECT id FROM passages
        WHERE id = ANY(CAST(:id AS bigint[])) AND claim_token = :token AND status = '{PassageStatus.PROCESSING}'
        ORDER BY id FOR UPDATE
    )
    UPDATE passages AS p SET
        status = v.status,
        processed_at = CASE WHEN v.status = '{PassageStatus.PROCESSED}' THEN CAST(:now AS timestamptz) END,
        velocity_bin = v.velocity_bin,
        vehicle_class = v.vehicle_class, window_start = v.window_start,
        filter_span_samples = v.filter_span_samples,
        f1_hz = v.f1_hz, f1_standard_error_hz = v.f1_se, f1_quality_db = v.f1_db, f1_reason = v.f1_reason,
        daf_reason = v.daf_reason,
        claim_token = NULL, lease_expires_at = NULL, last_error = NULL
    FROM unnest(
        CAST(:id AS bigint[]), CAST(:status AS varchar[]), CAST(:velocity_bin AS integer[]),
        CAST(:vehicle_class AS varchar[]),
        CAST(:window_start AS timestamptz[]), CAST(:filter_span_samples AS integer[]),
        CAST(:f1_hz AS double precision[]), CAST(:f1_se AS double precision[]),
        CAST(:f1_db AS double precision[]), CAST(:f1_reason AS varchar[]), CAST(:daf_reason AS varchar[])
    ) AS v(
        id, status, velocity_bin, vehicle_class, window_start, filter_span_samples, f1_hz, f1_se, f1_db,
        f1_reason, daf_reason
    )
    WHERE p.id = v.id AND p.id IN (SELECT id FROM mine)
    RETURNING p.id
""")


@dataclass(frozen=True)
class PassageResult:
    """What processing stores on the passage row itself.

    A passage of a bridge still estimating its f1 is stored ``awaiting_f1`` with its f1 only
    (no window, no filter span: those come when it is processed in full).
    """

    passage_id: int
    velocity_bin: int | None
    vehicle_class: str | None
    window_start: datetime | None
    filter_span_samples: int | None
    # The passage's f1 from its free-vibration tail (None with a reason when it has none).
    f1_hz: float | None = None
    f1_standard_error_hz: float | None = None
    f1_quality_db: float | None = None
    f1_reason: str | None = None
    status: str = PassageStatus.PROCESSED.value
    daf_reason: str | None = None


def finish_passages(
    session: Session, results: Sequence[PassageResult], token: str, now: datetime
) -> set[int]:
    """Mark those of the passages that this worker still holds processed (or awaiting their
    bridge's f1, as each result says); return their ids.

    A passage whose lease ran out may have been claimed by another worker in the
    meantime; its results must then be dropped, or it would count twice. The rows
    are locked in id order (the writers' order for passages) before they are updated;
    on PostgreSQL lock, check and update are one statement.
    """
    if not results:
        return set()
    if is_postgresql(session):
        rows = session.execute(
            _FINISH_PG,
            {
                "token": token,
                "now": now,
                "id": [r.passage_id for r in results],
                "status": [r.status for r in results],
                "velocity_bin": [r.velocity_bin for r in results],
                "vehicle_class": [r.vehicle_class for r in results],
                "window_start": [r.window_start for r in results],
                "filter_span_samples": [r.filter_span_samples for r in results],
                "f1_hz": [r.f1_hz for r in results],
                "f1_se": [r.f1_standard_error_hz for r in results],
                "f1_db": [r.f1_quality_db for r in results],
                "f1_reason": [r.f1_reason for r in results],
                "daf_reason": [r.daf_reason for r in results],
            },
        )
        return {row[0] for row in rows}
    mine = set(lock_still_claimed(session, [r.passage_id for r in results], token))
    chosen = [r for r in results if r.passage_id in mine]
    if chosen:
        table = cast_type(Table, Passage.__table__)
        p = table.c
        session.execute(
            update(table)
            .where(p.id == bindparam("pid"))
            .values(
                status=bindparam("status"),
                processed_at=bindparam("processed_at", type_=UTCDateTime()),
                velocity_bin=bindparam("vb"),
                vehicle_class=bindparam("vc"),
                window_start=bindparam("ws", type_=UTCDateTime()),
                filter_span_samples=bindparam("span"),
                f1_hz=bindparam("f1"),
                f1_standard_error_hz=bindparam("f1_se"),
                f1_quality_db=bindparam("f1_db"),
                f1_reason=bindparam("f1_reason"),
                daf_reason=bindparam("daf_reason"),
                claim_token=None,
                lease_expires_at=None,
                last_error=None,
            ),
            [
                {
                    "pid": r.passage_id,
                    "status": r.status,
                    "processed_at": now if r.status == PassageStatus.PROCESSED else None,
                    "vb": r.velocity_bin,
                    "vc": r.vehicle_class,
                    "ws": r.window_start,
                    "span": r.filter_span_samples,
                    "f1": r.f1_hz,
                    "f1_se": r.f1_standard_error_hz,
                    "f1_db": r.f1_quality_db,
                    "f1_reason": r.f1_reason,
                    "daf_reason": r.daf_reason,
                }
                for r in chosen
            ],
        )
    return mine


def lock_still_claimed(session: Session, ids: Sequence[int], token: str) -> list[int]:
    """Lock (in id order) and return those of ``ids`` that this worker still holds."""
    if not ids:
        return []
    stmt = (
        select(Passage.id)
        .where(Passage.id.in_(ids), Passage.claim_token == token, Passage.status == PassageStatus.PROCESSING)
        .order_by(Passage.id)
        .with_for_update()
    )
    return list(session.scalars(stmt))


def give_back_uncharged(session: Session, ids: Sequence[int], token: str) -> None:
    """Return claims to the queue and take back the attempt their claim counted."""
    if not ids:
        return
    session.execute(
        update(Passage)
        .where(
            Passage.id.in_(list(ids)),
            Passage.claim_token == token,
            Passage.status == PassageStatus.PROCESSING,
        )
        .values(
            status=PassageStatus.QUEUED.value,
            attempts=Passage.attempts - 1,
            claim_token=None,
            lease_expires_at=None,
        )
    )


def release_failed(session: Session, passage_id: int, token: str, error: str, max_attempts: int) -> None:
    """Give a failed passage back to the queue, or reject it when out of attempts."""
    passage = session.get(Passage, passage_id, with_for_update=True)
    if passage is None or passage.claim_token != token:
        return
    passage.last_error = error[:2000]
    passage.claim_token = None
    passage.lease_expires_at = None
    if passage.attempts >= max_attempts:
        passage.status = PassageStatus.REJECTED
        passage.last_error = OUT_OF_ATTEMPTS.format(attempts=passage.attempts, last_error=error)[:2000]
    else:
        passage.status = PassageStatus.QUEUED


def count_unfinished(session: Session, bridge_id: int | None = None) -> int:
    stmt = select(func.count()).select_from(Passage).where(Passage.status.in_(UNFINISHED_STATUSES))
    if bridge_id is not None:
        stmt = stmt.where(Passage.bridge_id == bridge_id)
    return int(session.scalar(stmt) or 0)
