"""SQL for alert rules, their events and what their evaluation reads."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from datetime import datetime
from typing import Any, NamedTuple, cast

from sqlalchemy import Table, and_, bindparam, func, insert, or_, select, update
from sqlalchemy.orm import Session

from app.db.models import AlertEvent, AlertRule, Baseline, Bridge, DamageWindow, Passage
from app.db.repositories.arrays import is_postgresql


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


_rules = cast(Table, AlertRule.__table__)
_bridges = cast(Table, Bridge.__table__)
_baselines = cast(Table, Baseline.__table__)
_windows = cast(Table, DamageWindow.__table__)
_events = cast(Table, AlertEvent.__table__)


@dataclass(frozen=True)
class RuleToEvaluate:
    """An enabled rule as its evaluation reads it, with what it needs of its bridge and of the
    bridge's active baseline (the calibration behind ``threshold: "auto"``; None without one)."""

    id: int
    bridge_id: int
    name: str
    indicator: str
    sensor_group: str | None
    threshold_auto: bool
    trigger_threshold: float | None
    clear_threshold: float | None
    for_windows: int
    min_coverage: float
    min_passages: int
    no_data_after_s: int
    max_rejected_share: float
    rejected_lookback_s: int
    endpoint_ids: list[int]
    state: str
    created_at: datetime
    bridge_name: str
    window_s: int
    baseline_pseudo_windows: int | None
    baseline_false_alarms_per_year: float | None


# Built once: it runs on every worker batch. Columns, not ORM rows: measured, an ORM read
# of the rules costs 0.6 ms, this 0.17.
# FOR UPDATE OF the rules only: the bridge row is shared by every worker of the bridge.
_LOCK_RULES = (
    select(
        *(_rules.c[f.name] for f in fields(RuleToEvaluate) if f.name in _rules.c),  # in field order
        _bridges.c.name.label("bridge_name"),
        _bridges.c.window_s,
        _baselines.c.score_n_pseudo_windows.label("baseline_pseudo_windows"),
        _baselines.c.false_alarms_per_year.label("baseline_false_alarms_per_year"),
    )
    .select_from(
        _rules.join(_bridges, _bridges.c.id == _rules.c.bridge_id).outerjoin(
            _baselines, _baselines.c.id == _bridges.c.active_baseline_id
        )
    )
    .where(_rules.c.bridge_id == bindparam("bridge_id"), _rules.c.enabled.is_(True))
    .order_by(_rules.c.id)
    .with_for_update(of=_rules)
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


class WindowValues(NamedTuple):
    """What rule evaluation reads of a window."""

    window_start: datetime
    window_end: datetime
    n_passages: int
    coverage: float | None
    di_percent: float | None
    di_by_group_percent: dict[str, float | None] | None
    damage_score: float | None


_NEWEST_WINDOWS = (
    select(*(_windows.c[name] for name in WindowValues._fields))
    .where(_windows.c.bridge_id == bindparam("bridge_id"), _windows.c.n_passages >= bindparam("min_passages"))
    .order_by(_windows.c.window_start.desc())
    .limit(bindparam("limit"))
)


def lock_rules_and_read_windows(
    session: Session, bridge_id: int, slack_windows: int
) -> tuple[list[RuleToEvaluate], list[WindowValues]]:
    """The bridge's enabled rules, locked in id order (one evaluator at a time per rule), then
    the newest windows any of them may count (newest first, at most the longest
    ``for_windows`` + ``slack_windows``); no windows read when there is no rule.

    The lock is taken after the window locks (bridge -> passages -> windows -> rules), the
    one order every writer uses, so two workers on one bridge queue here instead of
    deadlocking. A locking read returns the latest committed state of the rules, also after
    waiting for another evaluator. The windows are read by the next statement, whose
    snapshot is taken after the lock was granted: after waiting for another evaluator it
    includes the windows that evaluator committed (read in the locking statement, they would
    be those of before the wait). Sending both at once in psycopg's pipeline mode was
    measured no faster: its client side costs what the round trip saves.
    """
    rules = [
        RuleToEvaluate(*cast(tuple[Any, ...], row))
        for row in session.execute(_LOCK_RULES, {"bridge_id": bridge_id})
    ]
    if not rules:
        return [], []
    rows = session.execute(
        _NEWEST_WINDOWS,
        {
            "bridge_id": bridge_id,
            "min_passages": min(rule.min_passages for rule in rules),
            "limit": max(rule.for_windows for rule in rules) + slack_windows,
        },
    )
    return rules, [WindowValues(*cast(tuple[Any, ...], row)) for row in rows]


#: The columns of an event that `record_state_change` writes.
EVENT_COLUMNS = (
    "bridge_id",
    "rule_id",
    "from_state",
    "to_state",
    "occurred_at",
    "indicator",
    "value",
    "threshold",
    "window_start",
    "window_end",
    "details",
    "notified",
)


def _param(column: Any, name: str) -> Any:
    # Prefixed: an execution parameter named like a column of the UPDATE's table would be
    # taken as one more column to SET.
    return bindparam(f"event_{name}", type_=column.type)


# Built once (as the reads are): a transition's statements cost no construction and their
# cache key is computed once. The newest value and window stay as they were when the
# state changed with no counting window (None is never a counting window's value).
_SET_STATE = (
    update(_rules)
    .where(_rules.c.id == _param(_rules.c.id, "rule_id"))
    .values(
        state=_param(_rules.c.state, "to_state"),
        state_since=_param(_rules.c.state_since, "occurred_at"),
        evaluated_at=_param(_rules.c.evaluated_at, "occurred_at"),
        last_value=func.coalesce(_param(_rules.c.last_value, "value"), _rules.c.last_value),
        last_window_start=func.coalesce(
            _param(_rules.c.last_window_start, "window_start"), _rules.c.last_window_start
        ),
    )
)
_ADD_EVENT = (
    insert(_events)
    .values({name: _param(_events.c[name], name) for name in EVENT_COLUMNS})
    .returning(_events.c.id)
)
_ADD_EVENT_AND_SET_STATE = _ADD_EVENT.add_cte(_SET_STATE.cte("rule_state"))


def record_state_change(session: Session, event: Mapping[str, Any]) -> int:
    """Store an alert event (``event``: `EVENT_COLUMNS`) and its rule's new state (the
    event's ``to_state``, since its ``occurred_at``; its value and window if it has them);
    return the event's id. One statement on PostgreSQL (the UPDATE as a data-modifying CTE
    of the INSERT): a transition is one round trip, not two."""
    params = {f"event_{name}": event[name] for name in EVENT_COLUMNS}
    if is_postgresql(session):
        event_id = session.execute(_ADD_EVENT_AND_SET_STATE, params).scalar_one()
    else:
        session.execute(_SET_STATE, params)
        event_id = session.execute(_ADD_EVENT, params).scalar_one()
    # Written past the ORM: a copy of the rule loaded in this session would show the old state.
    loaded = session.identity_map.get(session.identity_key(AlertRule, event["rule_id"]))
    if loaded is not None:
        session.expire(loaded, ["state", "state_since", "evaluated_at", "last_value", "last_window_start"])
    return int(event_id)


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
