"""Engine and session factories for SQLite (embedded default) and PostgreSQL."""

from __future__ import annotations

import json
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

import orjson
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from app.config import SQLITE_BUSY_TIMEOUT_MS

READ_ONLY_OPTION = "shm_read_only"


def _prepare_sqlite_file(url: str) -> None:
    database = make_url(url).database
    if database and database != ":memory:":
        Path(database).parent.mkdir(parents=True, exist_ok=True)


def _configure_sqlite(engine: Engine, busy_timeout_ms: int) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # The embedded setup runs the API and a worker in one process: WAL lets
        # readers go on while the worker writes, and busy_timeout makes a writer
        # wait for the lock instead of failing at once.
        dbapi_connection.isolation_level = None  # we issue BEGIN ourselves, below
        cursor = dbapi_connection.cursor()
        # WAL persists in the file; switching to it needs an exclusive lock, so only
        # the first connection of a new file does it (migrations do, see migrate.py).
        if cursor.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
            cursor.execute("PRAGMA journal_mode=WAL")
        # FULL: a commit is on disk before the client hears 202, even across a power
        # loss (NORMAL in WAL mode may lose the last commits then). It costs one fsync
        # per commit, which the embedded default can afford.
        cursor.execute("PRAGMA synchronous=FULL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        # A writer takes the write lock up front (BEGIN IMMEDIATE), so two writers
        # queue on busy_timeout rather than deadlock on a read-to-write upgrade. A
        # reader begins DEFERRED and, under WAL, never waits for a writer: the
        # API's GETs stay fast while the worker writes.
        read_only = connection.get_execution_options().get(READ_ONLY_OPTION, False)
        connection.exec_driver_sql("BEGIN" if read_only else "BEGIN IMMEDIATE")


#: Connections beyond ``pool_size`` opened under a burst, and how long a checkout waits, s.
#: With the API's concurrency limit at most ``pool_size`` a checkout never waits; the timeout
#: is the backstop that turns a leak into 503s instead of a freeze.
POOL_MAX_OVERFLOW = 10
POOL_TIMEOUT_S = 10.0


#: Every PostgreSQL session's options (see `build_engine`).
POSTGRES_OPTIONS = "-c TimeZone=UTC"


def build_engine(
    url: str, *, sqlite_busy_timeout_ms: int = SQLITE_BUSY_TIMEOUT_MS, pool_size: int = 10
) -> Engine:
    """An engine whose pool keeps `pool_size` connections (the API sizes it from its limit)."""
    pool = {"pool_size": pool_size, "max_overflow": POOL_MAX_OVERFLOW, "pool_timeout": POOL_TIMEOUT_S}
    if url.startswith("sqlite"):
        _prepare_sqlite_file(url)
        if make_url(url).database in (None, "", ":memory:"):
            pool = {}  # an in-memory database is one connection (SingletonThreadPool)
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False},
            json_serializer=json_text,
            json_deserializer=orjson.loads,
            **pool,
        )
        _configure_sqlite(engine, sqlite_busy_timeout_ms)
        return engine
    # No pre-ping: it costs a round trip on every checkout (a tenth of an ingestion's
    # CPU). A connection the server dropped fails once, SQLAlchemy then invalidates the
    # pool, and the client gets a 503 to retry; recycling keeps idle ones from going stale.
    # orjson parses the JSON columns (two per window row; a page is a year of rows) and writes
    # them (three per ingested passage) faster than the json module.
    # Sessions in UTC: psycopg then hands back timestamps with `datetime.UTC` itself, which
    # UTCDateTime passes through (a named zone such as 'Etc/UTC' would need converting, value by
    # value: a year's page of windows holds 730 of them).
    return create_engine(
        url,
        pool_recycle=1800,
        json_serializer=json_text,
        json_deserializer=orjson.loads,
        connect_args={"options": POSTGRES_OPTIONS},
        **pool,
    )


def json_text(value: object) -> str:
    """A JSON column's text: orjson's, or the standard library's for what orjson refuses.

    One difference: orjson writes a ``NaN`` float as ``null``, where ``json.dumps`` writes the
    token ``NaN``, which is not JSON (PostgreSQL refuses it, and orjson could not read it back
    from SQLite). The service stores no NaN in a JSON column; missing values are None already.
    """
    try:
        return orjson.dumps(value, option=orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY).decode()
    except TypeError:
        return json.dumps(value)


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=False)


def engine_of(factory: sessionmaker[Session]) -> Engine:
    """The engine a `session_factory` binds its sessions to."""
    return cast(Engine, factory.kw["bind"])


#: Per session factory, its engine with the read-only option (`read_only_session`): made once, as
#: making it costs a fair part of a short read; weak, so a disposed factory leaves nothing behind.
_READ_ONLY_BINDS: weakref.WeakKeyDictionary[sessionmaker[Session], Engine] = weakref.WeakKeyDictionary()


def read_only_session(factory: sessionmaker[Session]) -> Session:
    """A session whose transactions begin as a reader's (on SQLite without the write lock).

    Nothing reaches the database or the pool until its first statement, so it can be made where
    no blocking call belongs (an event loop).
    """
    bind = _READ_ONLY_BINDS.get(factory)
    if bind is None:
        bind = _READ_ONLY_BINDS[factory] = engine_of(factory).execution_options(**{READ_ONLY_OPTION: True})
    return factory(bind=bind)


@contextmanager
def unit_of_work(factory: sessionmaker[Session], *, read_only: bool = False) -> Iterator[Session]:
    """One transaction: commit on success, roll back on any error.

    ``read_only`` lets SQLite begin without the write lock; it changes nothing on
    PostgreSQL, where readers never wait for writers anyway.
    """
    session = read_only_session(factory) if read_only else factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
