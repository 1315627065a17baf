"""SQL for bridges and their sensors."""

from __future__ import annotations

from datetime import datetime
from typing import Any, cast

from sqlalchemy import CursorResult, and_, func, select, update
from sqlalchemy.orm import Session, lazyload

from app.db.models import Baseline, Bridge, F1Source, Passage, PassageStatus, Sensor


def add_bridge(session: Session, bridge: Bridge, sensors: list[Sensor]) -> Bridge:
    """Insert a bridge with its sensors (in the given order) and flush to get the ids."""
    bridge.sensors = sensors
    session.add(bridge)
    session.flush()
    return bridge


def get_bridge(session: Session, bridge_id: int, *, with_sensors: bool = True) -> Bridge | None:
    """The bridge; without ``with_sensors`` its sensors load only if read (one query fewer)."""
    options = () if with_sensors else (lazyload(Bridge.sensors),)
    return session.get(Bridge, bridge_id, options=options)


def get_bridge_with_active_baseline(
    session: Session, bridge_id: int
) -> tuple[Bridge, Baseline | None] | None:
    """The bridge (its sensors load only if read) and its active baseline, in one query."""
    row = session.execute(
        select(Bridge, Baseline)
        .outerjoin(Baseline, Baseline.id == Bridge.active_baseline_id)
        .where(Bridge.id == bridge_id)
        .options(lazyload(Bridge.sensors))
    ).one_or_none()
    return None if row is None else (row[0], row[1])


def get_bridge_by_name(session: Session, name: str) -> Bridge | None:
    return session.scalars(select(Bridge).where(Bridge.name == name)).one_or_none()


def list_bridges(
    session: Session, *, after_id: int | None, limit: int, only_ids: frozenset[int] | None = None
) -> list[Bridge]:
    """Bridges by id, after `after_id` (keyset pagination: stable while bridges are added)."""
    query = select(Bridge).order_by(Bridge.id).limit(limit)
    if after_id is not None:
        query = query.where(Bridge.id > after_id)
    if only_ids is not None:
        query = query.where(Bridge.id.in_(sorted(only_ids)))
    return list(session.scalars(query))


def recent_passage_f1(session: Session, bridge_id: int, limit: int) -> list[tuple[float, float]]:
    """(f1_hz, standard error) of the bridge's latest ``limit`` passages that have an f1, newest first.

    A backward scan of ``ix_passages_bridge_measured``, stopping after ``limit`` rows with an f1.
    """
    rows = session.execute(
        select(Passage.f1_hz, Passage.f1_standard_error_hz)
        .where(Passage.bridge_id == bridge_id, Passage.f1_hz.is_not(None))
        .order_by(Passage.measured_at.desc(), Passage.id.desc())
        .limit(limit)
    )
    return [(float(f), float(se)) for f, se in rows if f is not None and se is not None]


def lock_bridge(session: Session, bridge_id: int) -> Bridge | None:
    """The bridge row, locked for update (the writers' order: bridge row first; SQLite writers
    already hold the database lock)."""
    return session.scalars(select(Bridge).where(Bridge.id == bridge_id).with_for_update()).one_or_none()


def passages_sampled_at_or_below(
    session: Session, bridge_id: int, rate_hz: float
) -> tuple[int, float | None]:
    """How many of the bridge's stored passages are sampled at ``rate_hz`` or slower, and the
    slowest rate among them, Hz (None when there are none).

    One aggregate over the bridge's passages, run only when its pre-filter changes.
    """
    count, lowest = session.execute(
        select(func.count(), func.min(Passage.sampling_rate_hz)).where(
            Passage.bridge_id == bridge_id, Passage.sampling_rate_hz <= rate_hz
        )
    ).one()
    return int(count), None if lowest is None else float(lowest)


def has_passages(session: Session, bridge_id: int) -> bool:
    return session.scalar(select(Passage.id).where(Passage.bridge_id == bridge_id).limit(1)) is not None


def awaiting_f1_estimates(session: Session, bridge_id: int) -> tuple[list[tuple[float, float]], int]:
    """(f1_hz, standard error) of the bridge's passages held for its f1 that have one, and how
    many are held in all (with or without an f1).

    Bounded by the start-up: a bridge holds passages only until its estimate is stable.
    """
    rows = session.execute(
        select(Passage.f1_hz, Passage.f1_standard_error_hz).where(
            Passage.bridge_id == bridge_id, Passage.status == PassageStatus.AWAITING_F1
        )
    ).all()
    estimates = [(float(f), float(se)) for f, se in rows if f is not None and se is not None]
    return estimates, len(rows)


def fix_estimated_f1(
    session: Session, bridge_id: int, f1_hz: float, standard_error_hz: float, count: int, now: datetime
) -> None:
    """Make the start-up estimate the bridge's f1 (the caller holds the bridge row)."""
    session.execute(
        update(Bridge)
        .where(Bridge.id == bridge_id, Bridge.f1_source == F1Source.ESTIMATING)
        .values(
            f1_hz=f1_hz,
            f1_source=F1Source.ESTIMATED.value,
            f1_since=now,
            f1_estimate_standard_error_hz=standard_error_hz,
            f1_estimate_count=count,
        )
    )


def requeue_for_f1(session: Session, bridge_id: int, *, claimed_too: bool = True) -> int:
    """Queue again the bridge's passages held for its f1 and, with `claimed_too`, those claimed
    by a worker (which saw no f1: their claim is cleared, so that worker's results are dropped
    at its write); return how many. Passage rows are locked in id order first, the writers'
    order after the bridge.
    """
    statuses = [PassageStatus.AWAITING_F1.value]
    if claimed_too:
        statuses.append(PassageStatus.PROCESSING.value)
    pending = and_(Passage.bridge_id == bridge_id, Passage.status.in_(statuses))
    session.execute(select(Passage.id).where(pending).order_by(Passage.id).with_for_update()).all()
    result = session.execute(
        update(Passage)
        .where(pending)
        .values(
            status=PassageStatus.QUEUED.value,
            attempts=0,
            claim_token=None,
            lease_expires_at=None,
            claim_batch_size=None,
            last_error=None,
            processed_at=None,
        )
        .execution_options(synchronize_session=False)
    )
    return int(cast(CursorResult[Any], result).rowcount or 0)
