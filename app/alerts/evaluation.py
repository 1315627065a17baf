"""Evaluating a bridge's alert rules, in the caller's transaction.

:func:`on_windows_changed` is called wherever a window's values change (a new passage, a
late passage into an old window, a baseline activation, a reprocess): it runs in the
transaction that changed the windows, so the state change, its event and its outbox rows
commit with the window update or not at all: a crash cannot lose a transition.

:func:`tick` runs periodically (the delivery loop calls it): it is the only path that
enters or leaves no_data, since inside a worker's transaction the batch being written is
not yet marked processed and freshness cannot be judged there; and the only one that
judges the rejected share (rejections change no window).

A window update costs two statements per bridge and batch, read as columns, not ORM rows:
the rules (locked, with their bridge's name and active baseline's calibration) and then,
if there are any, the newest windows they may count. Nothing is written unless a rule
changes state.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session

from app.alerts.indicators import indicator_value, score_threshold_for
from app.alerts.rules import Observation, State, Thresholds, Transition, step
from app.alerts.signing import new_message_id
from app.clock import iso_utc
from app.db.models import Bridge, DamageWindow
from app.db.repositories import alerts as repo
from app.db.repositories import webhooks as webhook_repo
from app.db.repositories.alerts import RuleToEvaluate, WindowValues

#: Windows read past the longest tail, for ones that do not count (coverage or value
#: missing); a rule whose newest ``for_windows + 8`` windows hold fewer counting ones sees
#: a shorter tail, which can delay (never invent) a firing.
TAIL_SLACK_WINDOWS = 8
#: The rejected share is judged over at least this many finished passages.
MIN_FINISHED_FOR_ERROR = 5


@dataclass(frozen=True)
class Tail:
    """The newest counting windows of a rule, oldest first."""

    values: list[float]
    newest: WindowValues | None


@dataclass(frozen=True)
class RecordedEvent:
    """An alert event as written (the row is `app.db.models.AlertEvent`)."""

    id: int
    rule_id: int
    from_state: str
    to_state: str
    notified: bool


def tail_of(rule: RuleToEvaluate, newest_first: Sequence[WindowValues]) -> Tail:
    """The rule's counting windows among ``newest_first``: the newest ``for_windows``."""
    values: list[float] = []
    newest: WindowValues | None = None
    for window in newest_first:
        value = indicator_value(window, rule.indicator, rule.sensor_group)
        if (
            value is None
            or window.n_passages < rule.min_passages
            or (window.coverage or 0.0) < rule.min_coverage
        ):
            continue
        values.append(value)
        newest = newest or window
        if len(values) == rule.for_windows:
            break
    return Tail(values[::-1], newest)


def thresholds_of(rule: RuleToEvaluate, auto_threshold: float | None = None) -> Thresholds | None:
    """The rule's numbers; an ``auto`` rule's trigger is the active baseline's calibrated
    score threshold (``auto_threshold``), None while there is none."""
    if rule.threshold_auto:
        if auto_threshold is None:
            return None
        clear = rule.clear_threshold if rule.clear_threshold is not None else auto_threshold
        return Thresholds(auto_threshold, min(clear, auto_threshold), rule.for_windows)
    if rule.trigger_threshold is None:
        return None
    clear = rule.clear_threshold if rule.clear_threshold is not None else rule.trigger_threshold
    return Thresholds(rule.trigger_threshold, clear, rule.for_windows)


def auto_threshold_of(rule: RuleToEvaluate) -> float | None:
    """The active baseline's calibrated damage-score threshold (``threshold: "auto"``)."""
    return score_threshold_for(
        rule.baseline_pseudo_windows, rule.baseline_false_alarms_per_year, rule.window_s
    )


class _Rejections:
    """The rejected share per lookback, read once per bridge and evaluation."""

    def __init__(self, session: Session, bridge_id: int, now: datetime) -> None:
        self.session, self.bridge_id, self.now = session, bridge_id, now
        self.cache: dict[int, tuple[int, int]] = {}

    def share(self, lookback_s: int) -> tuple[float | None, int]:
        if lookback_s not in self.cache:
            since = self.now - timedelta(seconds=lookback_s)
            self.cache[lookback_s] = repo.finished_counts(self.session, self.bridge_id, since)
        processed, rejected = self.cache[lookback_s]
        total = processed + rejected
        return (rejected / total if total else None), total

    def over(self, rule: RuleToEvaluate) -> tuple[bool, float | None]:
        share, total = self.share(rule.rejected_lookback_s)
        return (
            share is not None and total >= MIN_FINISHED_FOR_ERROR and share > rule.max_rejected_share
        ), share


def on_windows_changed(
    session: Session, bridge: Bridge, windows: Sequence[DamageWindow], now: datetime
) -> list[RecordedEvent]:
    """Evaluate the bridge's rules after ``windows`` changed; write events and outbox rows.

    Runs in the caller's transaction (never commits). The caller holds the window locks;
    the rule rows are locked here, after them. Returns the events written.
    """
    if not windows:
        return []
    return _evaluate_rules(session, bridge.id, now)


def on_windows_recomputed(
    session: Session, bridge_id: int, window_starts: Sequence[datetime], now: datetime
) -> list[RecordedEvent]:
    """`on_windows_changed` for callers that hold window starts, not rows (the worker's path)."""
    if not window_starts:
        return []
    return _evaluate_rules(session, bridge_id, now)


def _evaluate_rules(session: Session, bridge_id: int, now: datetime) -> list[RecordedEvent]:
    session.flush()  # window rows changed through the ORM, for the tail query
    # The lock first, the windows in the next statement: a statement reads what was
    # committed when it began, so the windows read after waiting for another evaluator's
    # lock include that evaluator's windows (the two cannot both miss each other's).
    rules, recent = repo.lock_rules_and_read_windows(session, bridge_id, TAIL_SLACK_WINDOWS)
    events = []
    for rule in rules:
        event = _evaluate(session, rule, tail_of(rule, recent), now, no_data=None, error=None)
        if event is not None:
            events.append(event)
    return events


def tick(session: Session, now: datetime) -> list[RecordedEvent]:
    """The periodic evaluation: no_data (and its end), the rejected share, for every bridge."""
    session.flush()
    events: list[RecordedEvent] = []
    for bridge_id in repo.bridges_with_enabled_rules(session):
        rules, recent = repo.lock_rules_and_read_windows(session, bridge_id, TAIL_SLACK_WINDOWS)
        last = repo.last_processed_at(session, bridge_id)
        rejections = _Rejections(session, bridge_id, now)
        for rule in rules:
            reference = max(last, rule.created_at) if last is not None else rule.created_at
            no_data = (now - reference).total_seconds() > rule.no_data_after_s
            error, share = rejections.over(rule)
            event = _evaluate(
                session,
                rule,
                tail_of(rule, recent),
                now,
                no_data=no_data,
                error=error,
                rejected_share=share,
                last_processed_at=last,
            )
            if event is not None:
                events.append(event)
    return events


def _evaluate(
    session: Session,
    rule: RuleToEvaluate,
    tail: Tail,
    now: datetime,
    *,
    no_data: bool | None,
    error: bool | None,
    rejected_share: float | None = None,
    last_processed_at: datetime | None = None,
) -> RecordedEvent | None:
    thresholds = thresholds_of(rule, auto_threshold_of(rule) if rule.threshold_auto else None)
    if thresholds is None:
        return None
    _, transition = step(
        State(rule.state), Observation(tail.values, no_data=no_data, error=error), thresholds
    )
    if transition is None:
        # Nothing is written: an UPDATE of every rule on every batch would cost more than
        # the evaluation itself (bench/bench_alerts.py).
        return None
    details: dict[str, Any] = {
        "tail": tail.values,
        "for_windows": rule.for_windows,
        "trigger_threshold": thresholds.trigger,
        "clear_threshold": thresholds.clear,
        "rejected_share": rejected_share,
    }
    if last_processed_at is not None:
        details["last_processed_at"] = _iso(last_processed_at)
    return record_transition(session, rule, transition, tail, thresholds, details, now)


def record_transition(
    session: Session,
    rule: RuleToEvaluate,
    transition: Transition,
    tail: Tail,
    thresholds: Thresholds,
    details: dict[str, Any],
    now: datetime,
) -> RecordedEvent:
    """Store the rule's new state and its event and, for a notified state, one outbox row per
    enabled endpoint: one round trip, two for a notified state (on PostgreSQL)."""
    threshold = thresholds.clear if transition.to_state is State.RESOLVED else thresholds.trigger
    window = tail.newest
    event = {
        "bridge_id": rule.bridge_id,
        "rule_id": rule.id,
        "from_state": transition.from_state.value,
        "to_state": transition.to_state.value,
        "occurred_at": now,
        "indicator": rule.indicator,
        "value": tail.values[-1] if tail.values else None,
        "threshold": threshold,
        "window_start": window.window_start if window is not None else None,
        "window_end": window.window_end if window is not None else None,
        "details": details,
        "notified": transition.notified,
    }
    event_id = repo.record_state_change(session, event)
    if transition.notified:
        webhook_repo.queue_deliveries(
            session,
            rule.bridge_id,
            {endpoint_id: new_message_id() for endpoint_id in rule.endpoint_ids},
            {
                "event_id": event_id,
                "event_type": f"alert.{transition.to_state.value}",
                "payload": alert_payload(rule, event_id, event, window),
                "status": "pending",
                "attempts": 0,
                "next_attempt_at": now,
                "created_at": now,
            },
        )
    return RecordedEvent(
        event_id, rule.id, transition.from_state.value, transition.to_state.value, transition.notified
    )


def _iso(moment: datetime | None) -> str | None:
    return iso_utc(moment) if moment is not None else None


def alert_payload(
    rule: RuleToEvaluate, event_id: int, event: dict[str, Any], window: WindowValues | None
) -> str:
    """The webhook body (Standard Webhooks shape: type, timestamp, data); links are API paths.

    ``event``: the event's columns as written."""
    base = f"/v1/bridges/{rule.bridge_id}"
    data = {
        "event_id": event_id,
        "bridge": {"id": rule.bridge_id, "name": rule.bridge_name},
        "rule": {
            "id": rule.id,
            "name": rule.name,
            "indicator": rule.indicator,
            "sensor_group": rule.sensor_group,
        },
        "state": event["to_state"],
        "previous_state": event["from_state"],
        "value": event["value"],
        "threshold": event["threshold"],
        "window": None
        if window is None
        else {
            "start": _iso(window.window_start),
            "end": _iso(window.window_end),
            "n_passages": window.n_passages,
            "coverage": window.coverage,
        },
        "links": {
            "bridge": base,
            "rule": f"{base}/alert-rules/{rule.id}",
            "alerts": f"{base}/alerts?rule_id={rule.id}",
            "damage_index": f"{base}/damage-index"
            + (f"?start={_iso(window.window_start)}" if window is not None else ""),
        },
    }
    return json.dumps(
        {"type": f"alert.{event['to_state']}", "timestamp": _iso(event["occurred_at"]), "data": data},
        separators=(",", ":"),
    )
