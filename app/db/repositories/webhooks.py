"""SQL for webhook endpoints, the delivery outbox and the attempts."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import Table, exists, insert, or_, select, update
from sqlalchemy.orm import Session

from app.db.models import WebhookAttempt, WebhookDelivery, WebhookEndpoint


def add(session: Session, row: WebhookEndpoint | WebhookDelivery | WebhookAttempt) -> None:
    session.add(row)
    session.flush()


def add_all(session: Session, rows: Sequence[WebhookDelivery]) -> None:
    session.add_all(rows)
    session.flush()


def get_endpoint(session: Session, bridge_id: int, endpoint_id: int) -> WebhookEndpoint | None:
    endpoint = session.get(WebhookEndpoint, endpoint_id)
    return endpoint if endpoint is not None and endpoint.bridge_id == bridge_id else None


def list_endpoints(
    session: Session, bridge_id: int, *, after_id: int | None, limit: int
) -> list[WebhookEndpoint]:
    query = (
        select(WebhookEndpoint)
        .where(WebhookEndpoint.bridge_id == bridge_id)
        .order_by(WebhookEndpoint.id)
        .limit(limit)
    )
    if after_id is not None:
        query = query.where(WebhookEndpoint.id > after_id)
    return list(session.scalars(query))


def endpoints_by_ids(session: Session, bridge_id: int, ids: Sequence[int]) -> list[WebhookEndpoint]:
    if not ids:
        return []
    return list(
        session.scalars(
            select(WebhookEndpoint)
            .where(WebhookEndpoint.bridge_id == bridge_id, WebhookEndpoint.id.in_(list(ids)))
            .order_by(WebhookEndpoint.id)
        )
    )


def enabled_endpoint_ids(session: Session, bridge_id: int, ids: Sequence[int]) -> list[int]:
    """Which of ``ids`` are enabled endpoints of the bridge, in id order."""
    if not ids:
        return []
    e = cast(Table, WebhookEndpoint.__table__).c
    return list(
        session.scalars(
            select(e.id)
            .where(e.bridge_id == bridge_id, e.id.in_(list(ids)), e.enabled.is_(True))
            .order_by(e.id)
        )
    )


def insert_deliveries(session: Session, rows: Sequence[dict[str, Any]]) -> None:
    """Write outbox rows (``rows``: their columns), in one statement."""
    if rows:
        session.execute(insert(cast(Table, WebhookDelivery.__table__)), list(rows))


def delete_endpoint(session: Session, endpoint: WebhookEndpoint) -> None:
    session.delete(endpoint)
    session.flush()


def any_due(session: Session, now: datetime) -> bool:
    """Whether a delivery is due: a cheap read, so an idle loop never takes SQLite's write lock."""
    return bool(
        session.scalar(
            select(
                exists().where(
                    WebhookDelivery.status == "pending",
                    WebhookDelivery.next_attempt_at <= now,
                    or_(WebhookDelivery.lease_expires_at.is_(None), WebhookDelivery.lease_expires_at < now),
                )
            )
        )
    )


def claim_due(session: Session, now: datetime, lease_s: float, limit: int) -> list[WebhookDelivery]:
    """Claim due deliveries: lease them and count the attempt now (a sender killed mid-send
    still uses up an attempt, and the message goes out again, same id, when the lease ends).

    SKIP LOCKED on PostgreSQL: two delivery loops take different rows instead of queueing;
    SQLite has one writer anyway (the clause is ignored there).
    """
    rows = list(
        session.scalars(
            select(WebhookDelivery)
            .where(
                WebhookDelivery.status == "pending",
                WebhookDelivery.next_attempt_at <= now,
                or_(WebhookDelivery.lease_expires_at.is_(None), WebhookDelivery.lease_expires_at < now),
            )
            .order_by(WebhookDelivery.next_attempt_at, WebhookDelivery.id)
            .limit(limit)
            .with_for_update(skip_locked=True)
        )
    )
    lease_until = now + timedelta(seconds=lease_s)
    for row in rows:
        row.lease_expires_at = lease_until
        row.attempts += 1
    session.flush()
    return rows


def get_delivery(session: Session, delivery_id: int) -> WebhookDelivery | None:
    return session.get(WebhookDelivery, delivery_id, with_for_update=True)


def abandon_pending(session: Session, endpoint_id: int, reason: str) -> None:
    session.execute(
        update(WebhookDelivery)
        .where(WebhookDelivery.endpoint_id == endpoint_id, WebhookDelivery.status == "pending")
        .values(status="abandoned", last_error=reason, lease_expires_at=None)
    )


def list_attempts(
    session: Session, endpoint_id: int, *, after_id: int | None, limit: int
) -> list[tuple[WebhookAttempt, WebhookDelivery]]:
    query = (
        select(WebhookAttempt, WebhookDelivery)
        .join(WebhookDelivery, WebhookDelivery.id == WebhookAttempt.delivery_id)
        .where(WebhookAttempt.endpoint_id == endpoint_id)
        .order_by(WebhookAttempt.id)
        .limit(limit)
    )
    if after_id is not None:
        query = query.where(WebhookAttempt.id > after_id)
    return [(a, d) for a, d in session.execute(query).all()]
