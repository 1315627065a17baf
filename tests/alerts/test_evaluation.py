"""``on_windows_changed`` and ``tick`` on a real database (SQLite and PostgreSQL)."""

from __future__ import annotations

import threading
import time
from datetime import timedelta

import pytest
from sqlalchemy import select

from app.alerts import manage
from app.alerts.evaluation import on_windows_changed, tick
from app.clock import utc_now
from app.db.engine import unit_of_work
from app.db.models import AlertEvent, AlertRule, Bridge, DamageWindow, WebhookDelivery
from tests.alerts.conftest import fast_settings
from tests.factories import T0, make_bridge, make_passage

DAY = timedelta(days=1)


def _window(session, bridge, day: int, di: float | None, n: int = 30, coverage: float = 1.0) -> DamageWindow:  # type: ignore[no-untyped-def]
    start = T0 + day * DAY
    window = session.get(DamageWindow, (bridge.id, start)) or DamageWindow(
        bridge_id=bridge.id, window_start=start, window_end=start + DAY, updated_at=utc_now()
    )
    window.di_percent, window.n_passages, window.coverage = di, n, coverage
    window.di_by_group_percent = {"C": None if di is None else 2 * di}
    session.add(window)
    return window


def _rule(session, bridge, endpoint_ids, **fields):  # type: ignore[no-untyped-def]
    values = {"name": "r", "indicator": "di_percent", "threshold": 10.0, "clear_threshold": 5.0}
    values.update(fields)
    values["endpoint_ids"] = endpoint_ids
    return manage.create_rule(session, bridge, values, utc_now())


def _states(session, rule_id):  # type: ignore[no-untyped-def]
    return [
        e.to_state
        for e in session.scalars(
            select(AlertEvent).where(AlertEvent.rule_id == rule_id).order_by(AlertEvent.id)
        )
    ]


def test_transitions_and_outbox_rows_commit_with_the_window_update_or_not_at_all(
    factory, database_url
) -> None:
    settings = fast_settings(database_url)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        endpoint = manage.create_endpoint(
            session, bridge, "http://127.0.0.1:9/", "", True, settings, utc_now()
        )
        rule_id = _rule(session, bridge, [endpoint.id], for_windows=2, min_passages=20, min_coverage=0.5).id
        bridge_id = bridge.id
    with pytest.raises(RuntimeError), unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        windows = [_window(session, bridge, 0, 20.0), _window(session, bridge, 1, 30.0)]
        assert [e.to_state for e in on_windows_changed(session, bridge, windows, utc_now())] == ["firing"]
        raise RuntimeError("crash before commit")
    with unit_of_work(factory, read_only=True) as session:
        assert _states(session, rule_id) == [] and session.scalars(select(WebhookDelivery)).all() == []
        assert session.get(AlertRule, rule_id).state == "normal"
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        # A window with too few passages, or too little coverage, does not count.
        w = [_window(session, bridge, 0, 20.0), _window(session, bridge, 1, 30.0, n=5)]
        on_windows_changed(session, bridge, w, utc_now())
        assert _states(session, rule_id) == ["pending"]
        w = [_window(session, bridge, 1, 30.0, coverage=0.2)]
        on_windows_changed(session, bridge, w, utc_now())
        assert _states(session, rule_id) == ["pending"]
        w = [_window(session, bridge, 1, 30.0)]
        on_windows_changed(session, bridge, w, utc_now())
        assert _states(session, rule_id) == ["pending", "firing"]
        w = [_window(session, bridge, 2, 7.0)]  # between clear and trigger: still firing
        on_windows_changed(session, bridge, w, utc_now())
        w = [_window(session, bridge, 2, 4.0)]  # a late passage lowers the newest window under clear
        on_windows_changed(session, bridge, w, utc_now())
    with unit_of_work(factory, read_only=True) as session:
        assert _states(session, rule_id) == ["pending", "firing", "resolved"]
        deliveries = session.scalars(select(WebhookDelivery).order_by(WebhookDelivery.id)).all()
        assert [d.event_type for d in deliveries] == ["alert.firing", "alert.resolved"]
        firing = session.scalars(select(AlertEvent).where(AlertEvent.to_state == "firing")).one()
        assert firing.value == 30.0 and firing.threshold == 10.0 and firing.details["tail"] == [20.0, 30.0]


def test_group_indicator_and_a_disabled_endpoint_gets_nothing(factory, database_url) -> None:
    settings = fast_settings(database_url)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        endpoint = manage.create_endpoint(
            session, bridge, "http://127.0.0.1:9/", "", False, settings, utc_now()
        )
        rule = _rule(
            session, bridge, [endpoint.id], indicator="group_di_percent", sensor_group="C", threshold=15.0
        )
        on_windows_changed(session, bridge, [_window(session, bridge, 0, 8.0)], utc_now())  # C = 16
        assert _states(session, rule.id) == ["firing"]
        assert session.scalars(select(WebhookDelivery)).all() == []


def test_tick_gives_no_data_after_an_outage_and_resolves_when_passages_return(factory, database_url) -> None:
    settings = fast_settings(database_url)
    now = utc_now()
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        endpoint = manage.create_endpoint(session, bridge, "http://127.0.0.1:9/", "", True, settings, now)
        rule = _rule(session, bridge, [endpoint.id], no_data_after_s=600)
        rule.created_at = now - timedelta(hours=1)
        passage = make_passage(session, bridge, "p1", T0, 16.0)
        passage.status, passage.processed_at = "processed", now - timedelta(minutes=30)
        bridge_id, rule_id = bridge.id, rule.id
    with unit_of_work(factory) as session:
        assert [e.to_state for e in tick(session, now)] == ["no_data"]
        assert tick(session, now + timedelta(seconds=30)) == []  # once
        # A window update cannot judge freshness: it leaves no_data alone.
        bridge = session.get(Bridge, bridge_id)
        assert on_windows_changed(session, bridge, [_window(session, bridge, 0, 1.0)], now) == []
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        passage = make_passage(session, bridge, "p2", T0 + timedelta(hours=1), 16.0)
        passage.status, passage.processed_at = "processed", now
    with unit_of_work(factory) as session:
        assert [e.to_state for e in tick(session, now + timedelta(seconds=60))] == ["resolved"]
    with unit_of_work(factory, read_only=True) as session:
        assert _states(session, rule_id) == ["no_data", "resolved"]
        types = [d.event_type for d in session.scalars(select(WebhookDelivery).order_by(WebhookDelivery.id))]
        assert types == ["alert.no_data", "alert.resolved"]


def test_rejected_share_over_the_maximum_is_an_error_that_never_resolves_meanwhile(
    factory, database_url
) -> None:
    now = utc_now()
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        rule = _rule(session, bridge, [], max_rejected_share=0.3, rejected_lookback_s=3600)
        for i in range(6):
            passage = make_passage(session, bridge, f"p{i}", now - timedelta(minutes=i + 1), 16.0)
            passage.status = "rejected" if i < 3 else "processed"
            passage.processed_at = None if i < 3 else now
        window = _window(session, bridge, 0, 20.0)
        assert [e.to_state for e in tick(session, now)] == ["error"]
        # A window update under the clear threshold does not resolve while the error lasts.
        window = _window(session, bridge, 0, 1.0)
        assert on_windows_changed(session, bridge, [window], now) == []
        assert tick(session, now) == []
        assert session.get(AlertRule, rule.id).state == "error"
        for i in range(6, 20):
            passage = make_passage(session, bridge, f"p{i}", now - timedelta(minutes=i + 1), 16.0)
            passage.status, passage.processed_at = "processed", now
        assert [e.to_state for e in tick(session, now)] == ["resolved"]
        assert (
            session.scalars(select(AlertEvent).where(AlertEvent.to_state == "error"))
            .one()
            .details["rejected_share"]
            == 0.5
        )


def test_two_evaluators_of_one_bridge_cannot_both_miss_each_others_windows(postgres_url) -> None:
    """Two transactions update different windows of one bridge, each alone under the trigger
    for two windows; together over. The second evaluator must wait for the first's rule lock,
    then read the windows after it committed: it sees both and fires. Without the lock it
    would see only its own window and stop at pending (checked by removing it)."""
    from app.db.engine import build_engine, session_factory

    engine = build_engine(postgres_url)
    factory = session_factory(engine)
    try:
        with unit_of_work(factory) as session:
            bridge = make_bridge(session)
            rule_id = _rule(session, bridge, [], for_windows=2).id
            _window(session, bridge, 0, 1.0)
            _window(session, bridge, 1, 1.0)
            bridge_id = bridge.id
        first_evaluated, second_started, release = threading.Event(), threading.Event(), threading.Event()
        results: dict[str, list[str]] = {}
        errors: list[BaseException] = []

        def evaluate(name: str, day: int, value: float, before: threading.Event | None) -> None:
            try:
                if before is not None:
                    assert before.wait(10)
                with unit_of_work(factory) as session:
                    bridge = session.get(Bridge, bridge_id)
                    window = _window(session, bridge, day, value)
                    if name == "second":
                        second_started.set()
                    results[name] = [
                        e.to_state for e in on_windows_changed(session, bridge, [window], utc_now())
                    ]
                    if name == "first":
                        first_evaluated.set()
                        assert release.wait(10)  # hold the rule lock, uncommitted
            except BaseException as exc:
                errors.append(exc)
                first_evaluated.set()

        first = threading.Thread(target=evaluate, args=("first", 0, 20.0, None))
        second = threading.Thread(target=evaluate, args=("second", 1, 30.0, first_evaluated))
        first.start()
        second.start()
        assert second_started.wait(10)
        time.sleep(0.5)  # the second reaches the rule lock and waits there
        assert "second" not in results  # still waiting for the first's lock
        release.set()
        first.join(10)
        second.join(10)
        assert not errors and not first.is_alive() and not second.is_alive()
        # The first saw [20, 1]: the newest window under the trigger, no transition.
        assert results == {"first": [], "second": ["firing"]}
        with unit_of_work(factory, read_only=True) as session:
            assert _states(session, rule_id) == ["firing"]
    finally:
        engine.dispose()


def test_a_bridge_without_enabled_rules_evaluates_to_nothing(factory) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        assert on_windows_changed(session, bridge, [_window(session, bridge, 0, 50.0)], utc_now()) == []
        rule = _rule(session, bridge, [])
        rule.enabled = False
        assert on_windows_changed(session, bridge, [_window(session, bridge, 0, 60.0)], utc_now()) == []
        assert _states(session, rule.id) == []


def test_a_transition_stores_the_rules_state_value_and_window_and_nothing_else(factory) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        rule = _rule(session, bridge, [], indicator="group_di_percent", sensor_group="C", threshold=15.0)
        before = {c: getattr(rule, c) for c in ("name", "indicator", "sensor_group", "trigger_threshold")}
        now = utc_now()
        on_windows_changed(session, bridge, [_window(session, bridge, 2, 8.0)], now)  # C = 16
        # The copy loaded in this session shows the new state (the row was written past the ORM).
        assert (rule.state, rule.last_value, rule.last_window_start) == ("firing", 16.0, T0 + 2 * DAY)
        rule_id = rule.id
    with unit_of_work(factory, read_only=True) as session:
        stored = session.get(AlertRule, rule_id)
        assert (stored.state, stored.last_value, stored.last_window_start) == ("firing", 16.0, T0 + 2 * DAY)
        assert stored.state_since == stored.evaluated_at == now
        assert {c: getattr(stored, c) for c in before} == before
