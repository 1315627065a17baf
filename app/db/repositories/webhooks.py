"""SQL for webhook endpoints, the delivery outbox and the attempts."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import Table, case, exists, insert, literal, or_, select, update
from sqlalchemy.orm import Session

from app.db.models import WebhookAttempt, WebhookDelivery, WebhookEndpoint

_deliveries = cast(Table, WebhookDelivery.__table__)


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


def queue_deliveries(
    session: Session,
    bridge_id: int,
    message_id_of: Mapping[int, str],
    values: Mapping[str, Any],
) -> None:
    """One outbox row (``values``, plus its endpoint and message id) per endpoint of
    ``message_id_of`` (endpoint id -> message id) that is an enabled endpoint of the bridge.

    One INSERT ... SELECT: the endpoints are filtered in SQL, not read first.
    """
    if not message_id_of:
        return
    e = cast(Table, WebhookEndpoint.__table__).c
    names = list(values)
    rows = select(
        e.id,
        case(dict(message_id_of), value=e.id),
        *(literal(values[name], type_=_deliveries.c[name].type) for name in names),
    ).where(e.bridge_id == bridge_id, e.enabled.is_(True), e.id.in_(list(message_id_of)))
    session.execute(insert(_deliveries).from_select(["endpoint_id", "message_id", *names], rows))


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
