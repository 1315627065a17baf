"""Real worker processes: killed mid-batch and restarted; two at once on PostgreSQL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from datetime import timedelta

import pytest
from sqlalchemy import func, select, text

from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import DamageWindow, Passage, PassageDaf, WindowAccumulator
from app.worker.loop import Worker
from tests.factories import T0, fleet, make_bridge

pytestmark = pytest.mark.slow


def start_worker(database_url: str, **env: str) -> subprocess.Popen:
    environment = {
        **os.environ,
        "SHM_DATABASE_URL": database_url,
        "SHM_WORKER_BATCH_SIZE": "10",
        "SHM_LOG_LEVEL": "WARNING",
        **env,
    }
    return subprocess.Popen(
        [sys.executable, "-m", "app.cli", "worker"],
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def status_counts(factory) -> dict[str, int]:  # type: ignore[no-untyped-def]
    with unit_of_work(factory, read_only=True) as session:
        return dict(session.execute(select(Passage.status, func.count()).group_by(Passage.status)).all())


def wait_for(predicate, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def assert_each_counted_once(factory, n: int) -> None:  # type: ignore[no-untyped-def]
    with unit_of_work(factory) as session:
        assert session.scalar(select(func.count()).select_from(PassageDaf)) == 15 * n
        assert session.scalar(select(func.sum(WindowAccumulator.count))) == 15 * n
        assert session.scalar(select(func.sum(DamageWindow.n_passages))) == n
        assert (
            session.scalar(select(func.count()).select_from(Passage).where(Passage.status == "processed"))
            == n
        )


def seed_passages(database_url: str, n: int):  # type: ignore[no-untyped-def]
    engine = build_engine(database_url)
    factory = session_factory(engine)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, n, T0, timedelta(minutes=7), prefix="p", seed=11)
    return engine, factory


def test_worker_killed_mid_batch_loses_nothing_and_counts_nothing_twice(database_url: str) -> None:
    n = 600
    engine, factory = seed_passages(database_url, n)
    process = start_worker(database_url, SHM_WORKER_LEASE_S="1")
    try:
        assert wait_for(lambda: status_counts(factory).get("processed", 0) >= 40, 60), (
            process.stderr.read().decode() if process.poll() is not None else "worker too slow"
        )
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    at_kill = status_counts(factory)
    assert at_kill.get("processed", 0) < n, "worker finished before it was killed: test inconclusive"

    time.sleep(1.1)  # the dead worker's lease runs out
    Worker(factory, Settings(database_url=database_url, worker_batch_size=50)).drain()
    assert status_counts(factory) == {"processed": n}
    assert_each_counted_once(factory, n)
    with unit_of_work(factory) as session:
        assert session.scalar(select(func.max(Passage.attempts))) <= 2
    engine.dispose()


def _other_connections(engine) -> int:  # type: ignore[no-untyped-def]
    with engine.connect() as connection:
        return int(
            connection.scalar(
                text(
                    "SELECT count(*) FROM pg_stat_activity"
                    " WHERE datname = current_database() AND pid <> pg_backend_pid()"
                )
            )
        )


def test_two_workers_on_postgresql_process_each_passage_exactly_once(postgres_url: str) -> None:
    n = 500
    # Both workers polling before the passages exist: a worker started a second later than the
    # other could otherwise find the queue already drained by the first.
    workers = [start_worker(postgres_url, SHM_LOG_LEVEL="INFO") for _ in range(2)]
    try:
        probe = build_engine(postgres_url)
        try:
            assert wait_for(lambda: _other_connections(probe) >= 2, 60), "the workers did not connect"
        finally:
            probe.dispose()
        engine, factory = seed_passages(postgres_url, n)
        done = wait_for(lambda: status_counts(factory).get("processed", 0) == n, 120)
    finally:
        for process in workers:
            process.send_signal(signal.SIGTERM)
        logs = [process.communicate(timeout=30)[1].decode() for process in workers]
    assert done, status_counts(factory)
    assert [p.returncode for p in workers] == [0, 0]
    # Both took part: each logged batches of its own.
    assert all(log.count('"batch processed"') > 0 for log in logs)
    assert_each_counted_once(factory, n)
    with unit_of_work(factory) as session:
        attempts = set(session.scalars(select(Passage.attempts)))
    assert attempts == {1}  # never claimed twice
    engine.dispose()
