"""Alerting fixtures: a session factory, a loopback webhook receiver, settings that allow it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.engine import build_engine, session_factory
from tests.alerts.receiver import Receiver, start_receiver


@pytest.fixture
def factory(database_url: str) -> Iterator[sessionmaker[Session]]:
    engine = build_engine(database_url)
    yield session_factory(engine)
    engine.dispose()


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    receiver, server = start_receiver()
    yield receiver
    server.shutdown()
    server.server_close()


def fast_settings(database_url: str, **overrides: object) -> Settings:
    """Loopback allowed and retries in tens of milliseconds, so tests run in seconds."""
    values: dict[str, object] = {
        "database_url": database_url,
        "webhook_allow_loopback": True,
        "webhook_retry_base_s": 0.05,
        "webhook_retry_max_delay_s": 0.2,
        "webhook_poll_interval_s": 0.02,
        "webhook_timeout_s": 2.0,
        "webhook_lease_s": 1.0,
        "worker_batch_size": 20,
        # Batches of exactly 20 (the worker otherwise grows its claims after full ones): the
        # end-to-end tests count on a damaged period arriving over several batches, so that a
        # rule passes through pending before firing, as it does when passages trickle in.
        "worker_max_batch_size": 20,
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]
