"""Worker fixtures: a session factory on a fresh database (SQLite and PostgreSQL)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy.orm import Session, sessionmaker

from app.db.engine import build_engine, session_factory


@pytest.fixture
def factory(database_url: str) -> Iterator[sessionmaker[Session]]:
    engine = build_engine(database_url)
    yield session_factory(engine)
    engine.dispose()
