"""API keys and the audit log."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import insert, select, update
from sqlalchemy.orm import Session

from app.db.models import ApiKey, AuditEvent


def add_key(session: Session, key: ApiKey) -> ApiKey:
    session.add(key)
    session.flush()
    return key


def key_by_prefix(session: Session, prefix: str) -> ApiKey | None:
    return session.scalar(select(ApiKey).where(ApiKey.prefix == prefix))


def get_key(session: Session, key_id: int) -> ApiKey | None:
    return session.get(ApiKey, key_id)


def keys_after(session: Session, after_id: int | None, limit: int) -> list[ApiKey]:
    query = select(ApiKey).order_by(ApiKey.id).limit(limit)
    if after_id is not None:
        query = query.where(ApiKey.id > after_id)
    return list(session.scalars(query))


def count_usable_keys(session: Session, now: datetime) -> int:
    """Keys neither revoked nor expired."""
    query = select(ApiKey.id).where(
        ApiKey.revoked_at.is_(None), (ApiKey.expires_at.is_(None)) | (ApiKey.expires_at > now)
    )
    return len(session.scalars(query).all())


def touch_last_used(session: Session, key_id: int, at: datetime) -> None:
    session.execute(update(ApiKey).where(ApiKey.id == key_id).values(last_used_at=at))


def add_audit_events(
    session: Session, events: Sequence[tuple[int | None, str | None, str, str, int, datetime]]
) -> None:
    """Store write actions, each ``(key id, key prefix, action, target, status, at)``.

    One Core multi-row INSERT: the API audits every write request, ingestion included, and an
    ORM object per event, flushed one by one, taxed every passage.
    """
    if not events:
        return
    rows = [
        {
            "api_key_id": key_id,
            "key_prefix": prefix,
            "action": action,
            "target": target[:500],
            "status": status,
            "at": at,
        }
        for key_id, prefix, action, target, status, at in events
    ]
    session.execute(insert(AuditEvent), rows)


def audit_events_after(session: Session, after_id: int | None, limit: int) -> list[AuditEvent]:
    query = select(AuditEvent).order_by(AuditEvent.id).limit(limit)
    if after_id is not None:
        query = query.where(AuditEvent.id > after_id)
    return list(session.scalars(query))
