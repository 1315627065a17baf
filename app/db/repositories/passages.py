"""SQL for passages, their raw traces and their per-sensor DAF."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Passage, PassageDaf, PassageTrace, Sensor


def find_by_vendor_id(session: Session, bridge_id: int, vendor_passage_id: str) -> Passage | None:
    return session.scalars(
        select(Passage).where(
            Passage.bridge_id == bridge_id, Passage.vendor_passage_id == vendor_passage_id
        )
    ).one_or_none()


def add_passage(session: Session, passage: Passage, trace: PassageTrace) -> Passage:
    """Insert a passage and its trace row; flushes, so a duplicate raises IntegrityError here."""
    session.add(passage)
    session.flush()
    trace.passage_id = passage.id
    session.add(trace)
    session.flush()
    return passage


def get_passage(session: Session, passage_id: int) -> Passage | None:
    return session.get(Passage, passage_id)


def get_trace(session: Session, passage_id: int) -> PassageTrace | None:
    return session.get(PassageTrace, passage_id)


def dafs_by_passage(session: Session, passage_ids: Sequence[int]) -> dict[int, dict[str, float | None]]:
    """``{passage id: {sensor code: DAF}}`` for the given passages, in the bridge's sensor order."""
    if not passage_ids:
        return {}
    rows = session.execute(
        select(PassageDaf.passage_id, Sensor.code, PassageDaf.daf)
        .join(Sensor, Sensor.id == PassageDaf.sensor_id)
        .where(PassageDaf.passage_id.in_(list(passage_ids)))
        .order_by(PassageDaf.passage_id, Sensor.position)
    )
    result: dict[int, dict[str, float | None]] = defaultdict(dict)
    for passage_id, code, daf in rows:
        result[passage_id][code] = daf
    return dict(result)


def list_passages(
    session: Session,
    bridge_id: int,
    *,
    start: datetime | None,
    end: datetime | None,
    status: str | None,
    after_id: int | None,
    limit: int,
) -> list[Passage]:
    """Passages of a bridge by id (keyset: a page never repeats or skips a row when new
    passages arrive), filtered on ``start <= measured_at < end`` and status."""
    query = select(Passage).where(Passage.bridge_id == bridge_id).order_by(Passage.id).limit(limit)
    if start is not None:
        query = query.where(Passage.measured_at >= start)
    if end is not None:
        query = query.where(Passage.measured_at < end)
    if status is not None:
        query = query.where(Passage.status == status)
    if after_id is not None:
        query = query.where(Passage.id > after_id)
    return list(session.scalars(query))
