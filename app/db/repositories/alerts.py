"""SQL for alert rules, their events and what their evaluation reads."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import and_, func, or_, select
from sqlalchemy.orm import Session

from app.db.models import AlertEvent, AlertRule, DamageWindow, Passage


def add(session: Session, row: AlertRule | AlertEvent) -> None:
    session.add(row)
    session.flush()


def get_rule(session: Session, bridge_id: int, rule_id: int) -> AlertRule | None:
    rule = session.get(AlertRule, rule_id)
    return rule if rule is not None and rule.bridge_id == bridge_id else None


def get_rule_by_name(session: Session, bridge_id: int, name: str) -> AlertRule | None:
    return session.scalars(
        select(AlertRule).where(AlertRule.bridge_id == bridge_id, AlertRule.name == name)
    ).one_or_none()


def list_rules(session: Session, bridge_id: int, *, after_id: int | None, limit: int) -> list[AlertRule]:
    query = select(AlertRule).where(AlertRule.bridge_id == bridge_id).order_by(AlertRule.id).limit(limit)
    if after_id is not None:
        query = query.where(AlertRule.id > after_id)
    return list(session.scalars(query))


def rules_naming_endpoint(session: Session, bridge_id: int, endpoint_id: int) -> list[AlertRule]:
    """The bridge's rules that send to ``endpoint_id`` (filtered here: JSON lists differ by backend)."""
    rules = session.scalars(select(AlertRule).where(AlertRule.bridge_id == bridge_id))
    return [rule for rule in rules if endpoint_id in (rule.endpoint_ids or [])]


def delete_rule(session: Session, rule: AlertRule) -> None:
    session.delete(rule)
    session.flush()


def lock_enabled_rules(session: Session, bridge_id: int) -> list[AlertRule]:
    """The bridge's enabled rules, locked in id order (one evaluator at a time per rule).

    Taken after the window locks (bridge -> passages -> windows -> rules), the one order
    every writer uses, so two workers on one bridge queue here instead of deadlocking.
    ``populate_existing``: the state must be the committed one, not a stale copy.
    """
    return list(
        session.scalars(
            select(AlertRule)
            .where(AlertRule.bridge_id == bridge_id, AlertRule.enabled.is_(True))
            .order_by(AlertRule.id)
            .with_for_update()
            .execution_options(populate_existing=True)
        )
    )


def bridges_with_enabled_rules(session: Session) -> list[int]:
    return list(
        session.scalars(
            select(AlertRule.bridge_id)
            .where(AlertRule.enabled.is_(True))
            .distinct()
            .order_by(AlertRule.bridge_id)
        )
    )


def newest_windows(session: Session, bridge_id: int, min_passages: int, limit: int) -> list[DamageWindow]:
    """The bridge's newest windows with at least ``min_passages``, newest first.

    The caller filters further (coverage, indicator present); ``limit`` bounds the read.
    """
    return list(
        session.scalars(
            select(DamageWindow)
            .where(DamageWindow.bridge_id == bridge_id, DamageWindow.n_passages >= min_passages)
            .order_by(DamageWindow.window_start.desc())
            .limit(limit)
        )
    )


def last_processed_at(session: Session, bridge_id: int) -> datetime | None:
    """When the bridge's newest processed passage was processed (ix_passages_bridge_processed)."""
    return session.scalar(
        select(func.max(Passage.processed_at)).where(
            Passage.bridge_id == bridge_id, Passage.processed_at.is_not(None)
        )
    )


def finished_counts(session: Session, bridge_id: int, measured_since: datetime) -> tuple[int, int]:
    """(processed, rejected) among the bridge's passages measured since ``measured_since``."""
    rows = session.execute(
        select(Passage.status, func.count())
        .where(
            Passage.bridge_id == bridge_id,
            Passage.measured_at >= measured_since,
            Passage.status.in_(("processed", "rejected")),
        )
        .group_by(Passage.status)
    ).all()
    counts = {status: int(n) for status, n in rows}
    return counts.get("processed", 0), counts.get("rejected", 0)


def get_event(session: Session, bridge_id: int, event_id: int) -> AlertEvent | None:
    event = session.get(AlertEvent, event_id)
    return event if event is not None and event.bridge_id == bridge_id else None


def list_events(
    session: Session,
    bridge_id: int,
    *,
    states: Sequence[str] | None,
    rule_id: int | None,
    start: datetime | None,
    end: datetime | None,
    after_id: int | None,
    limit: int,
) -> list[AlertEvent]:
    """Events of a bridge by id (the order they happened in), filtered; keyset-paginated."""
    query = select(AlertEvent).where(AlertEvent.bridge_id == bridge_id).order_by(AlertEvent.id).limit(limit)
    if states:
        query = query.where(AlertEvent.to_state.in_(list(states)))
    if rule_id is not None:
        query = query.where(AlertEvent.rule_id == rule_id)
    if start is not None:
        query = query.where(AlertEvent.occurred_at >= start)
    if end is not None:
        query = query.where(AlertEvent.occurred_at < end)
    if after_id is not None:
        query = query.where(AlertEvent.id > after_id)
    return list(session.scalars(query))


def rules_of_bridges(session: Session, bridge_ids: Sequence[int]) -> list[AlertRule]:
    """Every rule of the given bridges, by bridge and id (one query for the bridges list)."""
    if not bridge_ids:
        return []
    return list(
        session.scalars(
            select(AlertRule)
            .where(AlertRule.bridge_id.in_(list(bridge_ids)))
            .order_by(AlertRule.bridge_id, AlertRule.id)
        )
    )


def newest_events(session: Session, bridge_id: int, limit: int) -> list[AlertEvent]:
    """The bridge's newest events, newest first (ids are handed out in the order they happen)."""
    return list(
        session.scalars(
            select(AlertEvent)
            .where(AlertEvent.bridge_id == bridge_id)
            .order_by(AlertEvent.id.desc())
            .limit(limit)
        )
    )


@dataclass(frozen=True)
class EventMarker:
    """An alert event as a plot marker needs it (no ``details``: a JSON column per row would
    cost more to decode than the rest of the marker)."""

    id: int
    rule_id: int
    from_state: str
    to_state: str
    indicator: str
    value: float | None
    threshold: float | None
    window_start: datetime | None
    window_end: datetime | None
    occurred_at: datetime
    acknowledged_by: str | None


def events_in_period(
    session: Session,
    bridge_id: int,
    states: Sequence[str],
    start: datetime | None,
    end: datetime | None,
    limit: int,
) -> list[EventMarker]:
    """The newest ``limit`` events into ``states`` whose window overlaps [start, end), oldest first.

    By window, not by ``occurred_at``: a late passage or a baseline activation evaluates old
    windows long after their time, and a trend plot places an event at its window. An event
    without a window (no_data before any window counted) is placed at ``occurred_at``.
    A bridge has few events (one per state change), so the bridge's slice of
    ix_alert_events_bridge_occurred is read and filtered; no index on the windows is needed.
    """
    e = AlertEvent
    query = select(
        e.id,
        e.rule_id,
        e.from_state,
        e.to_state,
        e.indicator,
        e.value,
        e.threshold,
        e.window_start,
        e.window_end,
        e.occurred_at,
        e.acknowledged_by,
    ).where(e.bridge_id == bridge_id, e.to_state.in_(list(states)))
    if start is not None:
        query = query.where(or_(e.window_end > start, and_(e.window_end.is_(None), e.occurred_at >= start)))
    if end is not None:
        query = query.where(or_(e.window_start < end, and_(e.window_start.is_(None), e.occurred_at < end)))
    rows = session.execute(query.order_by(e.id.desc()).limit(limit)).all()
    return [EventMarker(*row) for row in reversed(rows)]
