"""The worker end to end on a real database (SQLite and PostgreSQL)."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import func, select

from app.clock import utc_now
from app.config import Settings
from app.db.engine import unit_of_work
from app.db.models import Bridge, DamageWindow, Passage, PassageDaf, WindowAccumulator
from app.services.baselines import create_baseline
from app.services.windows import window_bounds
from app.worker.loop import Worker
from tests.factories import T0, fleet, make_bridge
from tests.scratch import di_from_scratch

DAY = timedelta(days=1)


def settings_for(database_url: str, **overrides: object) -> Settings:
    return Settings(database_url=database_url, **({"worker_batch_size": 20} | overrides))  # type: ignore[arg-type]


def test_baseline_then_damage_raises_di_and_stored_equals_scratch(factory, database_url: str) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, 120, T0, DAY * 3 / 120, prefix="healthy", seed=1)
        fleet(session, bridge, 60, T0 + 3 * DAY, DAY / 60, prefix="still-healthy", seed=2)
        fleet(session, bridge, 60, T0 + 4 * DAY, DAY / 60, prefix="damaged", seed=3, damage=0.5)
        bridge_id = bridge.id
    worker = Worker(factory, settings_for(database_url))
    assert worker.drain() == 240

    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        baseline, _ = create_baseline(
            session,
            bridge,
            name="healthy",
            start=T0,
            end=T0 + 3 * DAY,
            vehicle_class=None,
            activate=True,
            include_multiple_presence=False,
            now=utc_now(),
        )
        assert baseline.vehicle_class == "1+1+3"
        assert baseline.n_passages == 120
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        windows = {w.window_start: w for w in session.scalars(select(DamageWindow))}
        healthy = windows[window_bounds(T0 + 3 * DAY, 86400)[0]]
        damaged = windows[window_bounds(T0 + 4 * DAY, 86400)[0]]
        assert healthy.di_percent is not None and damaged.di_percent is not None
        assert damaged.di_percent > 3 * healthy.di_percent
        assert damaged.di_by_group_percent["C"] > damaged.di_by_group_percent["A"]
        scratch = di_from_scratch(session, bridge, baseline.id)
        assert set(scratch) == set(windows)
        for start, window in windows.items():
            assert window.di_percent == pytest.approx(scratch[start].di_percent, rel=1e-9)
            assert window.n_bins == scratch[start].n_bins
            assert window.coverage == pytest.approx(scratch[start].coverage)
            for group, value in scratch[start].di_by_group_percent.items():
                assert window.di_by_group_percent[group] == pytest.approx(value, rel=1e-9)


def test_accumulators_conserve_every_daf(factory, database_url: str) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, 45, T0, timedelta(hours=1), prefix="p", seed=4)
    Worker(factory, settings_for(database_url)).drain()
    with unit_of_work(factory) as session:
        n_daf, sum_daf = session.execute(select(func.count(PassageDaf.daf), func.sum(PassageDaf.daf))).one()
        n_acc, sum_acc = session.execute(
            select(func.sum(WindowAccumulator.count), func.sum(WindowAccumulator.sum_daf))
        ).one()
        assert n_daf == 45 * 15 == n_acc
        assert sum_acc == pytest.approx(sum_daf, rel=1e-12)
        n_passages = session.scalar(select(func.sum(DamageWindow.n_passages)))
        assert n_passages == 45


def test_multiple_presence_is_processed_but_not_counted(factory, database_url: str) -> None:
    from tests.factories import make_passage

    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        make_passage(session, bridge, "solo", T0, 16.0)
        make_passage(session, bridge, "two-trucks", T0 + timedelta(minutes=1), 16.1, multiple_presence=True)
    Worker(factory, settings_for(database_url)).drain()
    with unit_of_work(factory) as session:
        statuses = session.scalars(select(Passage.status)).all()
        assert statuses == ["processed", "processed"]
        assert session.scalar(select(func.sum(WindowAccumulator.count))) == 15
        assert session.scalar(select(func.count()).select_from(PassageDaf)) == 30


def test_failing_passage_is_retried_then_rejected_without_blocking(factory, database_url: str) -> None:
    from app.db.models import PassageTrace

    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        passages = fleet(session, bridge, 5, T0, timedelta(minutes=5), prefix="p", seed=5)
        broken = session.get(PassageTrace, passages[2].id)
        broken.strain_encoded = broken.strain_encoded[:-8]  # corrupt: truncated
        broken_id = passages[2].id
    worker = Worker(factory, settings_for(database_url, worker_max_attempts=3))
    worker.drain()
    with unit_of_work(factory) as session:
        statuses = dict(session.execute(select(Passage.id, Passage.status)).all())
        assert statuses.pop(broken_id) == "rejected"
        assert set(statuses.values()) == {"processed"}
        rejected = session.get(Passage, broken_id)
        assert rejected.attempts == 3
        assert "TraceDecodeError" in rejected.last_error and "3 attempt" in rejected.last_error


def test_reprocess_rebuilds_the_stored_di(factory, database_url: str) -> None:
    from app.db.repositories.derived import stored_di
    from app.worker.reprocess import reprocess_bridge

    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, 60, T0, DAY / 30, prefix="h", seed=6)
        fleet(session, bridge, 30, T0 + 2 * DAY, DAY / 30, prefix="d", seed=7, damage=0.4)
        bridge_id = bridge.id
    settings = settings_for(database_url)
    Worker(factory, settings).drain()
    with unit_of_work(factory) as session:
        create_baseline(
            session,
            session.get(Bridge, bridge_id),
            name="h",
            start=T0,
            end=T0 + 2 * DAY,
            vehicle_class=None,
            activate=True,
            include_multiple_presence=False,
            now=utc_now(),
        )
    with unit_of_work(factory) as session:
        before = stored_di(session, bridge_id)
    assert len(before) == 3 and all(v is not None for v in before.values())

    report = reprocess_bridge(factory, settings, bridge_id, progress=False)
    assert report.ok and report.processed == 90
    with unit_of_work(factory) as session:
        after = stored_di(session, bridge_id)
    assert after.keys() == before.keys()
    for start in before:
        assert after[start] == pytest.approx(before[start], rel=1e-9)

    # A changed f1 changes the filter span, hence the DAFs and the DI.
    changed = reprocess_bridge(factory, settings, bridge_id, f1_hz=3.9, progress=False)
    assert changed.ok and changed.max_di_change_percent > 0
    with unit_of_work(factory) as session:
        spans = set(session.scalars(select(Passage.filter_span_samples)))
    assert spans == {257}  # 1000 Hz / 3.9 Hz = 256.4 -> nearest odd 257


def test_database_trouble_gives_claims_back_without_charging_an_attempt(
    factory, database_url: str, monkeypatch
) -> None:
    from sqlalchemy.exc import OperationalError

    import app.worker.loop as loop
    from app.worker.loop import DatabaseUnavailable

    with unit_of_work(factory) as session:
        fleet(session, make_bridge(session), 6, T0, timedelta(minutes=5), prefix="p", seed=8)
    real_write = loop.record_batch
    calls = {"n": 0}

    def flaky_write(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] <= 3:  # as many failures as there are attempts
            raise OperationalError("INSERT ...", {}, Exception("database is locked"))
        return real_write(*args, **kwargs)

    monkeypatch.setattr("app.worker.loop.record_batch", flaky_write)
    worker = Worker(factory, settings_for(database_url, worker_max_attempts=3))
    for _ in range(3):
        with pytest.raises(DatabaseUnavailable):
            worker.run_once()
        with unit_of_work(factory, read_only=True) as session:
            assert set(session.execute(select(Passage.status, Passage.attempts)).all()) == {("queued", 0)}
    assert worker.drain() == 6
    with unit_of_work(factory, read_only=True) as session:
        assert set(session.execute(select(Passage.status, Passage.attempts)).all()) == {("processed", 1)}


def test_a_baseline_keeps_its_passages_when_a_late_one_with_a_lower_id_commits(
    factory, database_url: str
) -> None:
    # On PostgreSQL ids are handed out before commit: a passage whose ingestion was still
    # open when the baseline was built can carry a lower id than the baseline's members.
    from app.db.models import Baseline
    from app.db.repositories.derived import stored_di
    from app.worker.reprocess import reprocess_bridge
    from tests.factories import make_passage

    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        for i in range(30):
            make_passage(
                session, bridge, f"p{i}", T0 + timedelta(minutes=10 * i), 15.0 + 0.1 * i, passage_id=1000 + i
            )
        bridge_id = bridge.id
    settings = settings_for(database_url)
    Worker(factory, settings).drain()
    with unit_of_work(factory) as session:
        baseline, _ = create_baseline(
            session,
            session.get(Bridge, bridge_id),
            name="h",
            start=T0,
            end=T0 + DAY,
            vehicle_class=None,
            activate=True,
            include_multiple_presence=False,
            now=utc_now(),
        )
        baseline_id = baseline.id
    with unit_of_work(factory) as session:
        make_passage(
            session,
            session.get(Bridge, bridge_id),
            "late",
            T0 + timedelta(hours=2),
            18.0,
            damage=2.0,
            passage_id=5,
        )
    Worker(factory, settings).drain()
    with unit_of_work(factory, read_only=True) as session:
        before = stored_di(session, bridge_id)
    report = reprocess_bridge(factory, settings, bridge_id, progress=False)
    with unit_of_work(factory, read_only=True) as session:
        assert session.get(Baseline, baseline_id).n_passages == 30
        after = stored_di(session, bridge_id)
    assert report.ok
    for start in before:
        assert after[start] == pytest.approx(before[start], rel=1e-9)


def test_the_claim_doubles_while_the_queue_is_deep_and_shrinks_once_it_is_not(
    factory, database_url: str
) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, 100, T0, timedelta(minutes=5), prefix="deep", seed=7)
    worker = Worker(factory, settings_for(database_url, worker_batch_size=10, worker_max_batch_size=40))
    claimed = [worker.run_once().claimed for _ in range(6)]
    # 10 full -> 20 full -> 40 full -> 40 asked, 30 left -> back to 10: nothing left.
    assert claimed == [10, 20, 40, 30, 0, 0]
    assert worker.claim_size == 10
