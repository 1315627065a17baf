"""Use cases for alert rules, webhook endpoints and alert events (no HTTP, no SQL, no commit)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session

from app.alerts import signing, targets
from app.alerts.indicators import Indicator
from app.alerts.rules import State
from app.clock import iso_utc
from app.config import Settings
from app.db.models import AlertEvent, AlertRule, Bridge, WebhookDelivery, WebhookEndpoint
from app.db.repositories import alerts as repo
from app.db.repositories import webhooks as webhook_repo
from app.errors import Conflict, InvalidInput, NotFound, field_error

DEFAULT_NO_DATA_AFTER_S = 3600
DEFAULT_MAX_REJECTED_SHARE = 0.2
DEFAULT_REJECTED_LOOKBACK_S = 3600


def _invalid(field: str, message: str, kind: str) -> InvalidInput:
    return InvalidInput(message, errors=[field_error(["body", field], message, kind)])


def _check_rule(session: Session, bridge: Bridge, rule: AlertRule) -> None:
    """The rules across fields; `InvalidInput` naming the field."""
    if rule.threshold_auto and rule.indicator != Indicator.DAMAGE_SCORE:
        raise _invalid("threshold", "threshold 'auto' exists for the damage score only.", "threshold_auto")
    if rule.indicator == Indicator.GROUP_DI_PERCENT:
        groups = {sensor.sensor_group for sensor in bridge.sensors}
        if rule.sensor_group not in groups:
            raise _invalid(
                "sensor_group",
                f"group_di_percent needs a sensor_group of this bridge (one of {sorted(groups)}).",
                "unknown_group",
            )
    elif rule.sensor_group is not None:
        raise _invalid("sensor_group", "sensor_group goes with group_di_percent only.", "unexpected_group")
    if not rule.threshold_auto:
        if rule.trigger_threshold is None:
            raise _invalid("threshold", "a numeric threshold (or 'auto') is required.", "missing")
        if rule.clear_threshold is not None and rule.clear_threshold > rule.trigger_threshold:
            raise _invalid(
                "clear_threshold", "the clear threshold must not exceed the trigger threshold.", "hysteresis"
            )
    missing = sorted(
        set(rule.endpoint_ids)
        - {e.id for e in webhook_repo.endpoints_by_ids(session, bridge.id, rule.endpoint_ids)}
    )
    if missing:
        raise _invalid("endpoint_ids", f"no webhook endpoints {missing} on this bridge.", "unknown_endpoint")


def _apply(rule: AlertRule, fields: Mapping[str, Any]) -> None:
    for key, value in fields.items():
        if key == "threshold":
            rule.threshold_auto = value == "auto"
            rule.trigger_threshold = None if value == "auto" else float(value)
        elif key == "endpoint_ids":
            rule.endpoint_ids = sorted(set(value))
        else:
            setattr(rule, key, value)


def create_rule(session: Session, bridge: Bridge, fields: Mapping[str, Any], now: datetime) -> AlertRule:
    """A rule in state normal. ``fields``: validated request fields (threshold number or 'auto')."""
    if repo.get_rule_by_name(session, bridge.id, fields["name"]) is not None:
        raise Conflict(f"This bridge already has a rule named {fields['name']!r}.")
    rule = AlertRule(
        bridge_id=bridge.id,
        enabled=True,
        indicator=Indicator.DAMAGE_SCORE.value,
        for_windows=1,
        min_coverage=0.0,
        min_passages=1,
        no_data_after_s=DEFAULT_NO_DATA_AFTER_S,
        max_rejected_share=DEFAULT_MAX_REJECTED_SHARE,
        rejected_lookback_s=DEFAULT_REJECTED_LOOKBACK_S,
        endpoint_ids=[],
        threshold_auto=True,
        state="normal",
        state_since=now,
        created_at=now,
        updated_at=now,
    )
    _apply(rule, fields)
    _check_rule(session, bridge, rule)
    repo.add(session, rule)
    return rule


def require_rule(session: Session, bridge_id: int, rule_id: int) -> AlertRule:
    rule = repo.get_rule(session, bridge_id, rule_id)
    if rule is None:
        raise NotFound(f"No alert rule {rule_id} on bridge {bridge_id}.")
    return rule


def update_rule(
    session: Session, bridge: Bridge, rule_id: int, fields: Mapping[str, Any], now: datetime
) -> AlertRule:
    """Change a rule's settings; its state stays and the next evaluation applies the new ones."""
    rule = require_rule(session, bridge.id, rule_id)
    renamed = "name" in fields and fields["name"] != rule.name
    if renamed and repo.get_rule_by_name(session, bridge.id, fields["name"]) is not None:
        raise Conflict(f"This bridge already has a rule named {fields['name']!r}.")
    _apply(rule, fields)
    _check_rule(session, bridge, rule)
    rule.updated_at = now
    session.flush()
    return rule


def delete_rule(session: Session, bridge_id: int, rule_id: int) -> None:
    repo.delete_rule(session, require_rule(session, bridge_id, rule_id))


def list_rules(session: Session, bridge_id: int, after_id: int | None, limit: int) -> list[AlertRule]:
    return repo.list_rules(session, bridge_id, after_id=after_id, limit=limit)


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
    return repo.list_events(
        session,
        bridge_id,
        states=states,
        rule_id=rule_id,
        start=start,
        end=end,
        after_id=after_id,
        limit=limit,
    )


def acknowledge(session: Session, bridge_id: int, event_id: int, by: str, now: datetime) -> AlertEvent:
    """Record who acknowledged an event and when; a repeat keeps the first acknowledgement."""
    event = repo.get_event(session, bridge_id, event_id)
    if event is None:
        raise NotFound(f"No alert event {event_id} on bridge {bridge_id}.")
    if event.acknowledged_at is None:
        event.acknowledged_at, event.acknowledged_by = now, by
        session.flush()
    return event


# --- Webhook endpoints ---


def check_url(url: str, settings: Settings) -> None:
    try:
        targets.resolve(
            url, allow_loopback=settings.webhook_allow_loopback, allow_private=settings.webhook_allow_private
        )
    except targets.UnsafeTarget as exc:
        raise InvalidInput(
            f"This webhook URL is refused: {exc}.",
            errors=[field_error(["body", "url"], str(exc), "url_not_allowed")],
        ) from None


def create_endpoint(
    session: Session,
    bridge: Bridge,
    url: str,
    description: str,
    enabled: bool,
    settings: Settings,
    now: datetime,
) -> WebhookEndpoint:
    """A new endpoint with a fresh secret (the caller shows it once)."""
    check_url(url, settings)
    endpoint = WebhookEndpoint(
        bridge_id=bridge.id,
        url=url,
        description=description,
        enabled=enabled,
        status="active",
        secret=signing.new_secret(),
        created_at=now,
        updated_at=now,
    )
    webhook_repo.add(session, endpoint)
    return endpoint


def list_endpoints(
    session: Session, bridge_id: int, after_id: int | None, limit: int
) -> list[WebhookEndpoint]:
    return webhook_repo.list_endpoints(session, bridge_id, after_id=after_id, limit=limit)


def require_endpoint(session: Session, bridge_id: int, endpoint_id: int) -> WebhookEndpoint:
    endpoint = webhook_repo.get_endpoint(session, bridge_id, endpoint_id)
    if endpoint is None:
        raise NotFound(f"No webhook endpoint {endpoint_id} on bridge {bridge_id}.")
    return endpoint


def update_endpoint(
    session: Session,
    bridge_id: int,
    endpoint_id: int,
    fields: Mapping[str, Any],
    settings: Settings,
    now: datetime,
) -> WebhookEndpoint:
    endpoint = require_endpoint(session, bridge_id, endpoint_id)
    if "url" in fields:
        check_url(fields["url"], settings)
        endpoint.url = fields["url"]
    if "description" in fields:
        endpoint.description = fields["description"]
    if "enabled" in fields:
        endpoint.enabled = fields["enabled"]
        if fields["enabled"] and endpoint.status == "disabled":
            endpoint.status, endpoint.status_reason = "active", None
    endpoint.updated_at = now
    session.flush()
    return endpoint


def rotate_secret(
    session: Session, bridge_id: int, endpoint_id: int, settings: Settings, now: datetime
) -> WebhookEndpoint:
    """A new secret; the old one still signs (a second signature) for the overlap."""
    endpoint = require_endpoint(session, bridge_id, endpoint_id)
    endpoint.previous_secret = endpoint.secret
    endpoint.previous_secret_expires_at = now + timedelta(seconds=settings.webhook_secret_overlap_s)
    endpoint.secret = signing.new_secret()
    endpoint.updated_at = now
    session.flush()
    return endpoint


def delete_endpoint(session: Session, bridge_id: int, endpoint_id: int) -> None:
    """Delete an endpoint, its pending messages and its attempts; rules stop naming it."""
    endpoint = require_endpoint(session, bridge_id, endpoint_id)
    for rule in repo.rules_naming_endpoint(session, bridge_id, endpoint_id):
        rule.endpoint_ids = [i for i in rule.endpoint_ids if i != endpoint_id]
    webhook_repo.delete_endpoint(session, endpoint)


def send_test(session: Session, bridge: Bridge, endpoint_id: int, now: datetime) -> WebhookDelivery:
    """Queue a ``test`` message to the endpoint (sent by the delivery loop like any other)."""
    endpoint = require_endpoint(session, bridge.id, endpoint_id)
    if not endpoint.enabled:
        raise Conflict("This endpoint is disabled; enable it first.")
    stamp = iso_utc(now)
    body = json.dumps(
        {
            "type": "test",
            "timestamp": stamp,
            "data": {"bridge": {"id": bridge.id, "name": bridge.name}, "endpoint_id": endpoint.id},
        },
        separators=(",", ":"),
    )
    delivery = WebhookDelivery(
        endpoint_id=endpoint.id,
        event_id=None,
        message_id=signing.new_message_id(),
        event_type="test",
        payload=body,
        status="pending",
        attempts=0,
        next_attempt_at=now,
        created_at=now,
    )
    webhook_repo.add(session, delivery)
    return delivery


def list_attempts(
    session: Session, bridge_id: int, endpoint_id: int, after_id: int | None, limit: int
) -> list[tuple[Any, WebhookDelivery]]:
    require_endpoint(session, bridge_id, endpoint_id)
    return webhook_repo.list_attempts(session, endpoint_id, after_id=after_id, limit=limit)


# --- Reading alert state for the dashboard ---

#: Events drawn as markers on the trend plots: the notified transitions (a breach shorter
#: than for_windows, pending, notified nobody and is not marked).
MARKER_STATES: tuple[str, ...] = tuple(
    s.value for s in (State.FIRING, State.RESOLVED, State.NO_DATA, State.ERROR)
)
#: A bridge's alert state is its most urgent enabled rule's, in this order.
STATE_URGENCY: tuple[str, ...] = tuple(
    s.value for s in (State.ERROR, State.FIRING, State.NO_DATA, State.PENDING, State.RESOLVED, State.NORMAL)
)


def rules_by_bridge(session: Session, bridge_ids: Sequence[int]) -> dict[int, list[AlertRule]]:
    """Every rule of each bridge, by id (one query however many bridges)."""
    result: dict[int, list[AlertRule]] = {bridge_id: [] for bridge_id in bridge_ids}
    for rule in repo.rules_of_bridges(session, bridge_ids):
        result[rule.bridge_id].append(rule)
    return result


def bridge_alert_state(rules: Sequence[AlertRule]) -> str | None:
    """The most urgent state among the enabled rules; None when no rule is enabled."""
    states = {rule.state for rule in rules if rule.enabled}
    return next((state for state in STATE_URGENCY if state in states), None)


def recent_events(session: Session, bridge_id: int, limit: int) -> list[AlertEvent]:
    """The bridge's newest events, newest first."""
    return repo.newest_events(session, bridge_id, limit)


def marker_events(
    session: Session, bridge_id: int, start: datetime | None, end: datetime | None, limit: int
) -> list[repo.EventMarker]:
    """The notified events whose window overlaps [start, end), oldest first (the newest ``limit``)."""
    return repo.events_in_period(session, bridge_id, MARKER_STATES, start, end, limit)
