"""Shared fixtures: a fresh, migrated database per test on SQLite and on PostgreSQL.

Every database is built by running the Alembic migrations (once per session into a
template, then copied per test), so the migrations are what every test runs on.
PostgreSQL tests run when a server answers; with ``CI`` set they must run, so an
unreachable server fails them instead of skipping.
"""

from __future__ import annotations

import copy
import fcntl
import os
import shutil
import tempfile
import uuid
from collections import Counter
from collections.abc import Callable, Generator, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from app.db.migrate import upgrade_to_head
from tests.demo import early

POSTGRES_ADMIN_URL = os.environ.get(
    "SHM_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)
ON_CI = bool(os.environ.get("CI"))

#: Files that run longest (minutes of wall time, much of it waiting on a clock), started first so
#: that, on two processes (``make test``: pytest-xdist, one file at a time), the other process
#: works through the rest meanwhile instead of one of them being left to finish last.
LONGEST_FILES = ("tests/scale/test_scale_out.py",)
#: Started in the background when collection ends (`tests.demo.early`); its test only reads the
#: outcome, so it goes after every other file but those that run alone.
BACKGROUND_FILE = early.DEMO_TEST.split("::")[0]


def _file_rank(path: str, slow_files: set[str], alone_files: set[str]) -> int:
    if path in LONGEST_FILES:
        return LONGEST_FILES.index(path)
    if path in alone_files:
        # Last: a test that must run alone waits for the other process's current test.
        return len(LONGEST_FILES) + 3
    if path == BACKGROUND_FILE:
        return len(LONGEST_FILES) + 2
    return len(LONGEST_FILES) + (0 if path in slow_files else 1)


def _unique_node_ids(items: list[pytest.Item]) -> None:
    """Give schemathesis's items (one per operation, ``test_x[GET /path]``) node ids of their own
    names: they all carry the test function's id, and pytest-xdist finds a test by its id, so
    on two processes it ran the first operation only and reported 1 test for 37."""
    counts = Counter(item.nodeid for item in items)
    for item in items:
        if counts[item.nodeid] > 1 and item.parent is not None:
            nodeid = f"{item.parent.nodeid}::{item.name}"
            if hasattr(item, "_id"):  # pytest 9: a structured NodeId
                item._id = type(item._id).parse(nodeid)
            else:
                item._nodeid = nodeid
    duplicates = [nodeid for nodeid, n in Counter(item.nodeid for item in items).items() if n > 1]
    assert not duplicates, f"tests sharing a node id would be run once on several processes: {duplicates}"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest files first, then files with a ``slow`` test, then the rest, and files with a test
    that runs ``alone`` last; each file whole and in its own order (a stable sort of whole
    files), so module fixtures are built once."""
    _unique_node_ids(items)
    slow_files = {item.location[0] for item in items if item.get_closest_marker("slow")}
    alone_files = {item.location[0] for item in items if item.get_closest_marker("alone")}
    items.sort(key=lambda item: _file_rank(item.location[0], slow_files, alone_files))


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the demo now if its test is to run (`tests.demo.early` says why)."""
    if early.is_starter() and any(item.nodeid == early.DEMO_TEST for item in session.items):
        early.start(early.run_directory())


def pytest_sessionfinish(session: pytest.Session) -> None:
    early.finish()


@contextmanager
def _alone_or_beside_others(item: pytest.Item) -> Iterator[None]:
    """On several processes (pytest-xdist), a test marked ``alone`` holds an exclusive lock shared
    by the run's processes and every other test a shared one: the tests that measure throughput
    run with no other test beside them, as they do in one process."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run is None:
        yield
        return
    alone = item.get_closest_marker("alone") is not None
    if alone:
        early.wait_if_started()  # the background demo would share the machine too
    with open(Path(tempfile.gettempdir()) / f"shm-tests-{run}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(
    item: pytest.Item, nextitem: pytest.Item | None
) -> Generator[None, object, object]:
    with _alone_or_beside_others(item):
        return (yield)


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
def postgres_url_factory() -> Iterator[Callable[[str], str]]:
    """Databases copied from a template database, each dropped at the test's teardown."""
    names: list[str] = []

    def create(template: str) -> str:
        name = f"shm_test_{uuid.uuid4().hex[:12]}"
        _admin_execute(f'CREATE DATABASE "{name}" TEMPLATE "{template}"')
        names.append(name)
        return _database_url(name)

    yield create
    for name in names:
        _admin_execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture
def postgres_url(postgres_template: str, postgres_url_factory: Callable[[str], str]) -> str:
    return postgres_url_factory(postgres_template)


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest) -> str:
    """A fresh migrated database; every test using it runs on both backends."""
    if request.param == "postgresql":
        return request.getfixturevalue("postgres_url")
    return request.getfixturevalue("sqlite_url")


class Snapshots:
    """Databases loaded once per session and backend, copied for each test that asks.

    A loader that posts and processes hundreds of passages takes seconds; the tests that start
    from its result may still write (a baseline, an alert rule), so each one gets its own copy
    of the loaded database (a file copy on SQLite, ``CREATE DATABASE ... TEMPLATE`` on
    PostgreSQL, as for the migrated template) and of the loader's result: no test sees another's
    writes. ``load(database_url)`` must leave no connection open (an app's lifespan disposes
    its engine), since PostgreSQL copies only a database nobody is connected to.
    """

    def __init__(self, request: pytest.FixtureRequest, directory: Path) -> None:
        self._request = request
        self._directory = directory
        self._loaded: dict[tuple[str, str], tuple[str, Any]] = {}
        self._postgres_names: list[str] = []

    def copy(
        self, request: pytest.FixtureRequest, like: str, key: str, load: Callable[[str], Any]
    ) -> tuple[str, Any]:
        """A fresh copy of the ``key`` database, on the backend of the URL ``like``, for the test
        of ``request``: its URL and the loader's result."""
        backend = make_url(like).get_backend_name()
        if (backend, key) not in self._loaded:
            self._loaded[(backend, key)] = self._load(backend, key, load)
        source, result = self._loaded[(backend, key)]
        if backend == "postgresql":
            url: str = request.getfixturevalue("postgres_url_factory")(source)
        else:
            path = request.getfixturevalue("tmp_path") / f"{key}.sqlite3"
            shutil.copyfile(source, path)
            url = f"sqlite:///{path}"
        return url, copy.deepcopy(result)

    def _load(self, backend: str, key: str, load: Callable[[str], Any]) -> tuple[str, Any]:
        if backend == "postgresql":
            template: str = self._request.getfixturevalue("postgres_template")
            name = f"shm_snapshot_{key}_{uuid.uuid4().hex[:8]}"
            _admin_execute(f'CREATE DATABASE "{name}" TEMPLATE "{template}"')
            self._postgres_names.append(name)
            return name, load(_database_url(name))
        path = self._directory / f"{key}.sqlite3"
        shutil.copyfile(self._request.getfixturevalue("sqlite_template"), path)
        result = load(f"sqlite:///{path}")
        assert not Path(f"{path}-wal").exists(), "the loader left a connection open"
        return str(path), result

    def drop(self) -> None:
        for name in self._postgres_names:
            _admin_execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def snapshots(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Snapshots]:
    store = Snapshots(request, tmp_path_factory.mktemp("snapshots"))
    yield store
    store.drop()
