"""Shared fixtures: a fresh, migrated database per test on SQLite and on PostgreSQL.

Every database is built by running the Alembic migrations (once per session into a
template, then copied per test), so the migrations are what every test runs on.
PostgreSQL tests run when a server answers; with ``CI`` set they must run, so an
unreachable server fails them instead of skipping.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from app.db.migrate import upgrade_to_head

POSTGRES_ADMIN_URL = os.environ.get(
    "SHM_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)
ON_CI = bool(os.environ.get("CI"))

#: Files that run longest (minutes of wall time, much of it waiting on a clock), started first so
#: that, on two processes (``make test``: pytest-xdist, one file at a time), the other process
#: works through the rest meanwhile instead of one of them being left to finish last.
LONGEST_FILES = (
    "tests/demo/test_demo_console.py",
    "tests/scale/test_scale_out.py",
    "tests/api/test_under_load.py",
)


def _file_rank(path: str, slow_files: set[str]) -> int:
    if path in LONGEST_FILES:
        return LONGEST_FILES.index(path)
    return len(LONGEST_FILES) + (0 if path in slow_files else 1)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest files first, then files with a ``slow`` test, then the rest; each file whole and
    in its own order (a stable sort of whole files), so module fixtures are built once."""
    slow_files = {item.location[0] for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: _file_rank(item.location[0], slow_files))


def _postgres_reachable() -> str | None:
    try:
        engine = create_engine(POSTGRES_ADMIN_URL, connect_args={"connect_timeout": 3})
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
        engine.dispose()
        return None
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def _admin_execute(statement: str) -> None:
    engine = create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with engine.connect() as connection:
        connection.execute(text(statement))
    engine.dispose()


def _database_url(name: str) -> str:
    return make_url(POSTGRES_ADMIN_URL).set(database=name).render_as_string(hide_password=False)


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "template.sqlite3"
    upgrade_to_head(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def postgres_template() -> Iterator[str]:
    problem = _postgres_reachable()
    if problem:
        if ON_CI:
            pytest.fail(f"PostgreSQL is mandatory on CI and is unreachable: {problem}")
        pytest.skip(f"PostgreSQL unreachable ({problem}); set CI=1 to make this fatal")
    name = f"shm_template_{os.getpid()}"
    _admin_execute(f'DROP DATABASE IF EXISTS "{name}"')
    _admin_execute(f'CREATE DATABASE "{name}"')
    upgrade_to_head(_database_url(name))
    yield name
    _admin_execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture
def sqlite_url(sqlite_template: Path, tmp_path: Path) -> str:
    path = tmp_path / "shm.sqlite3"
    shutil.copyfile(sqlite_template, path)
    return f"sqlite:///{path}"


@pytest.fixture
def postgres_url(postgres_template: str) -> Iterator[str]:
    name = f"shm_test_{uuid.uuid4().hex[:12]}"
    _admin_execute(f'CREATE DATABASE "{name}" TEMPLATE "{postgres_template}"')
    yield _database_url(name)
    _admin_execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest) -> str:
    """A fresh migrated database; every test using it runs on both backends."""
    if request.param == "postgresql":
        return request.getfixturevalue("postgres_url")
    return request.getfixturevalue("sqlite_url")
