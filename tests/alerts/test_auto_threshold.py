"""A ``damage_score`` rule with ``threshold: "auto"`` on windows the worker scores."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import select

from app.alerts import manage
from app.analysis.damage_score import false_alarm_probability, score_threshold
from app.clock import utc_now
from app.db.engine import unit_of_work
from app.db.models import AlertEvent, AlertRule, Bridge
from app.worker.loop import Worker
from tests.alerts.conftest import fast_settings
from tests.factories import T0, build_active_baseline, fleet, make_bridge

DAY = timedelta(days=1)


def test_an_auto_rule_stays_normal_on_healthy_windows_and_fires_on_a_damaged_one(
    factory, database_url
) -> None:
    settings = fast_settings(database_url)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, 120, T0, DAY * 3 / 120, prefix="healthy", seed=1)
        fleet(session, bridge, 40, T0 + 3 * DAY, DAY / 40, prefix="still-healthy", seed=2)
        rule_id = manage.create_rule(
            session,
            bridge,
            {"name": "score", "indicator": "damage_score", "threshold": "auto", "endpoint_ids": []},
            utc_now(),
        ).id
        bridge_id = bridge.id
    Worker(factory, settings).drain()
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        build_active_baseline(session, bridge, T0, T0 + 3 * DAY)
    with unit_of_work(factory, read_only=True) as session:
        assert session.get(AlertRule, rule_id).state == "normal"
        assert session.scalars(select(AlertEvent)).all() == []
    with unit_of_work(factory) as session:
        fleet(
            session,
            session.get(Bridge, bridge_id),
            40,
            T0 + 4 * DAY,
            DAY / 40,
            prefix="d",
            seed=3,
            damage=0.5,
        )
    Worker(factory, settings).drain()
    with unit_of_work(factory, read_only=True) as session:
        rule = session.get(AlertRule, rule_id)
        assert rule.state == "firing"
        events = list(session.scalars(select(AlertEvent).where(AlertEvent.rule_id == rule_id)))
        assert [e.to_state for e in events] == ["firing"]
        expected = score_threshold(false_alarm_probability(86_400.0, 1.0))
        assert rule.last_value > expected + 3  # far above it, not a marginal crossing
        assert events[0].details["trigger_threshold"] == pytest.approx(expected)
