"""SQL behind ``GET /metrics``: every figure is read from the database at scrape time.

So the figures are the same whichever process answers (API, several workers) and survive
restarts; the price is a few aggregate queries per scrape (the latency histogram scans the
processed passages: fine for a scrape every 15-60 s at this service's volumes).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import Any

from sqlalchemy import Float, and_, case, cast, func, select
from sqlalchemy.orm import Session
from sqlalchemy.sql.elements import ColumnElement

from app.db.models import AlertRule, Bridge, DamageWindow, Passage, WebhookAttempt, WebhookDelivery


def _seconds_between(session: Session, start: Any, end: Any) -> ColumnElement[Any]:
    if session.get_bind().dialect.name == "postgresql":
        return func.extract("epoch", end - start)
    return (func.julianday(end) - func.julianday(start)) * 86400.0


def passages_by_status(session: Session) -> list[tuple[int, str, int]]:
    rows = session.execute(
        select(Passage.bridge_id, Passage.status, func.count()).group_by(Passage.bridge_id, Passage.status)
    ).all()
    return [(int(b), str(s), int(n)) for b, s, n in rows]


def oldest_unfinished_received_at(session: Session) -> datetime | None:
    return session.scalar(
        select(func.min(Passage.received_at)).where(Passage.status.in_(("queued", "processing")))
    )


def processing_latency_buckets(session: Session, bounds_s: Sequence[float]) -> tuple[list[int], int, float]:
    """(cumulative counts per bound, count, sum of seconds) of received -> processed."""
    seconds = _seconds_between(session, Passage.received_at, Passage.processed_at)
    columns = [func.sum(case((seconds <= bound, 1), else_=0)) for bound in bounds_s]
    row = session.execute(
        select(func.count(), func.sum(cast(seconds, Float)), *columns).where(
            Passage.status == "processed", Passage.processed_at.is_not(None)
        )
    ).one()
    count, total = int(row[0] or 0), float(row[1] or 0.0)
    return [int(v or 0) for v in row[2:]], count, total


def webhook_attempts(session: Session) -> list[tuple[int, bool, int]]:
    rows = session.execute(
        select(WebhookAttempt.endpoint_id, WebhookAttempt.succeeded, func.count()).group_by(
            WebhookAttempt.endpoint_id, WebhookAttempt.succeeded
        )
    ).all()
    return [(int(e), bool(s), int(n)) for e, s, n in rows]


def deliveries_by_status(session: Session) -> list[tuple[str, int]]:
    rows = session.execute(
        select(WebhookDelivery.status, func.count()).group_by(WebhookDelivery.status)
    ).all()
    return [(str(s), int(n)) for s, n in rows]


def oldest_pending_delivery(session: Session) -> datetime | None:
    return session.scalar(
        select(func.min(WebhookDelivery.created_at)).where(WebhookDelivery.status == "pending")
    )


def latest_windows(session: Session) -> list[DamageWindow]:
    """Each bridge's newest window that has a DI."""
    newest = (
        select(DamageWindow.bridge_id, func.max(DamageWindow.window_start).label("start"))
        .where(DamageWindow.di_percent.is_not(None))
        .group_by(DamageWindow.bridge_id)
        .subquery()
    )
    return list(
        session.scalars(
            select(DamageWindow).join(
                newest,
                and_(
                    DamageWindow.bridge_id == newest.c.bridge_id, DamageWindow.window_start == newest.c.start
                ),
            )
        )
    )


def rules_by_state(session: Session) -> list[tuple[int, str, int]]:
    rows = session.execute(
        select(AlertRule.bridge_id, AlertRule.state, func.count())
        .where(AlertRule.enabled.is_(True))
        .group_by(AlertRule.bridge_id, AlertRule.state)
    ).all()
    return [(int(b), str(s), int(n)) for b, s, n in rows]


def bridges_f1(session: Session) -> list[tuple[int, float | None, str]]:
    """(bridge id, f1 in use or None while estimating, f1 source) of every bridge."""
    rows = session.execute(select(Bridge.id, Bridge.f1_hz, Bridge.f1_source).order_by(Bridge.id)).all()
    return [(int(b), None if f is None else float(f), str(s)) for b, f, s in rows]


def recent_passage_f1_by_bridge(session: Session, limit: int) -> dict[int, list[tuple[float, float]]]:
    """Each bridge's latest ``limit`` passages' (f1_hz, standard error), those that have one.

    One statement for all bridges (a window function ranks each bridge's passages by
    measured_at), the same passages `app.db.repositories.bridges.recent_passage_f1` picks.
    """
    rank = (
        func.row_number()
        .over(partition_by=Passage.bridge_id, order_by=(Passage.measured_at.desc(), Passage.id.desc()))
        .label("rank")
    )
    ranked = (
        select(Passage.bridge_id, Passage.f1_hz, Passage.f1_standard_error_hz, rank)
        .where(Passage.f1_hz.is_not(None), Passage.f1_standard_error_hz.is_not(None))
        .subquery()
    )
    rows = session.execute(
        select(ranked.c.bridge_id, ranked.c.f1_hz, ranked.c.f1_standard_error_hz).where(
            ranked.c.rank <= limit
        )
    ).all()
    result: dict[int, list[tuple[float, float]]] = {}
    for bridge_id, f1_hz, se in rows:
        result.setdefault(int(bridge_id), []).append((float(f1_hz), float(se)))
    return result
