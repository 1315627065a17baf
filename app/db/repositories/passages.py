"""SQL for passages, their raw traces and their per-sensor DAF.

Traces are written in `WRITE_ENCODING` (``app.db.trace_codec``): the row stores the encoding's
name and step, so rows of any encoding stay readable (`decode_trace_row`).

Ingestion is the hot path (150+ passages/s of 120 KB traces): it uses Core statements, not
the ORM unit of work, and an ``INSERT ... ON CONFLICT DO NOTHING`` on the vendor id, so that a
new passage costs two inserts and no savepoint, and a concurrent duplicate waits for the
first copy's transaction and then inserts nothing (PostgreSQL and SQLite both have it).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import psycopg
from numpy.typing import ArrayLike, NDArray
from psycopg.pq import TransactionStatus
from psycopg_pool import AsyncConnectionPool, PoolTimeout
from sqlalchemy import Table, bindparam, insert, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import DBAPIError
from sqlalchemy.exc import TimeoutError as SqlAlchemyTimeout
from sqlalchemy.orm import Session
from sqlalchemy.pool import PoolProxiedConnection

from app.db import trace_codec
from app.db.engine import POSTGRES_OPTIONS
from app.db.models import Passage, PassageDaf, PassageTrace, Sensor
from app.db.repositories.arrays import bound_params, compiled_once

if TYPE_CHECKING:
    from app.db.repositories.queue import ClaimedTrace

# The encoding of new trace rows. Only the storage benchmark changes it (to F32LE, to
# measure the legacy layout beside the compressed one in the same run).
WRITE_ENCODING = trace_codec.DEFAULT_ENCODING

# Statements built once: building one per request (``.values(**row)``) costs more CPU than
# the round trip itself; with bound parameters SQLAlchemy compiles each once and caches it.
_SENSOR_CODES = (
    select(Sensor.code).where(Sensor.bridge_id == bindparam("bridge_id")).order_by(Sensor.position)
)
# Declarative tables are typed as FromClause; they are Tables (what insert() takes).
_PASSAGES = cast(Table, Passage.__table__)
_TRACES = cast(Table, PassageTrace.__table__)
_INSERT_PASSAGE = {
    name: dialect_insert(_PASSAGES)
    .on_conflict_do_nothing(index_elements=["bridge_id", "vendor_passage_id"])
    .returning(_PASSAGES.c.id)
    for name, dialect_insert in (("postgresql", postgresql.insert), ("sqlite", sqlite.insert))
}
_INSERT_TRACE = insert(_TRACES)


def _insert_passage_with_trace_pg() -> Any:
    # PostgreSQL: passage and trace in ONE statement (a data-modifying CTE), one round trip
    # fewer per passage; when the vendor id exists the CTE yields no row and neither is inserted.
    columns = [c for c in _PASSAGES.c if c.name != "id" and c.name in _PASSAGE_VALUE_NAMES]
    new_passage = (
        postgresql.insert(_PASSAGES)
        .values({c.name: bindparam(c.name, type_=c.type) for c in columns})
        .on_conflict_do_nothing(index_elements=["bridge_id", "vendor_passage_id"])
        .returning(_PASSAGES.c.id)
        .cte("new_passage")
    )
    return (
        insert(_TRACES)
        .from_select(
            ["passage_id", "sensor_codes", "encoding", "step_microstrain", "strain_encoded"],
            select(
                new_passage.c.id,
                bindparam("trace_sensor_codes", type_=_TRACES.c.sensor_codes.type),
                bindparam("trace_encoding", type_=_TRACES.c.encoding.type),
                bindparam("trace_step_microstrain", type_=_TRACES.c.step_microstrain.type),
                bindparam("trace_encoded", type_=_TRACES.c.strain_encoded.type),
            ),
        )
        .returning(_TRACES.c.passage_id)
    )


_PASSAGE_VALUE_NAMES = frozenset(
    {
        "bridge_id",
        "vendor_passage_id",
        "body_sha256",
        "measured_at",
        "received_at",
        "speed_m_s",
        "axle_weights_kn",
        "axle_spacings_m",
        "sampling_rate_hz",
        "n_samples",
        "missing_sensors",
        "temperature_c",
        "lane",
        "multiple_presence",
        "status",
        "attempts",
    }
)
_INSERT_PASSAGE_WITH_TRACE_PG = _insert_passage_with_trace_pg()


def sensor_codes(session: Session, bridge_id: int) -> list[str]:
    """The bridge's sensor codes in its order (empty if there is no such bridge)."""
    return list(session.connection().execute(_SENSOR_CODES, {"bridge_id": bridge_id}).scalars())


def find_by_vendor_id(session: Session, bridge_id: int, vendor_passage_id: str) -> Passage | None:
    return session.scalars(
        select(Passage).where(Passage.bridge_id == bridge_id, Passage.vendor_passage_id == vendor_passage_id)
    ).one_or_none()


def trace_columns(strain_microstrain: ArrayLike, encoding: str | None = None) -> dict[str, Any]:
    """The ``encoding``, ``step_microstrain`` and ``strain_encoded`` columns of a trace row.

    Parameters
    ----------
    strain_microstrain : array_like, shape (n_sensors, n_samples)
        Strain, microstrain, rows in the row's ``sensor_codes`` order.
    encoding : str, optional
        One of ``trace_codec.ENCODINGS``; default `WRITE_ENCODING`.
    """
    encoded = trace_codec.encode_traces(strain_microstrain, encoding or WRITE_ENCODING)
    return {
        "encoding": encoded.encoding,
        "step_microstrain": encoded.step_microstrain,
        "strain_encoded": encoded.data,
    }


def decode_trace_row(trace: PassageTrace | ClaimedTrace, n_samples: int) -> NDArray[np.floating]:
    """A trace row's strain, shape (len(trace.sensor_codes), n_samples), microstrain.

    float32 for legacy ``f32le`` rows, float64 for quantised ones (within half a step of
    what was stored); `trace_codec.TraceDecodeError` (a ValueError) for a corrupt row.
    """
    return trace_codec.decode_traces(
        trace.strain_encoded, trace.encoding, trace.step_microstrain, len(trace.sensor_codes), n_samples
    )


def insert_passage_if_new(
    session: Session, values: dict[str, Any], sensor_codes: Sequence[str], traces_f32: bytes
) -> int | None:
    """Insert a passage and its trace row; None (and nothing inserted) if its vendor id exists.

    Parameters
    ----------
    values : dict
        Column values of the passage row (without ``id``).
    sensor_codes : sequence of str
        Row order of `traces_f32`.
    traces_f32 : bytes
        float32 little-endian, row-major, shape (len(sensor_codes), n_samples); stored in
        `WRITE_ENCODING`. Encoded before the insert, so a duplicate costs the encoding too
        (duplicates are retries, rare against new passages).
    """
    connection = session.connection()
    if connection.dialect.name == "postgresql" and set(values) == _PASSAGE_VALUE_NAMES:
        row = _insert_passage_with_trace_pg_once(connection, values, sensor_codes, traces_f32)
        return None if row is None else int(row)
    trace = trace_columns(_strain_of(traces_f32, sensor_codes))
    statement = _INSERT_PASSAGE[connection.dialect.name]
    passage_id = connection.execute(statement, values).scalar_one_or_none()
    if passage_id is None:
        return None
    connection.execute(_INSERT_TRACE, {"passage_id": passage_id, "sensor_codes": list(sensor_codes), **trace})
    return int(passage_id)


def _pg_params(values: dict[str, Any], sensor_codes: Sequence[str], trace: dict[str, Any]) -> dict[str, Any]:
    return {
        **values,
        "trace_sensor_codes": list(sensor_codes),
        "trace_encoding": trace["encoding"],
        "trace_step_microstrain": trace["step_microstrain"],
        "trace_encoded": trace["strain_encoded"],
    }


def can_insert_without_session(engine: Engine) -> bool:
    """Whether `insert_new_passage_autocommit` works on this engine: PostgreSQL only."""
    return engine.dialect.name == "postgresql"


def insert_new_passage_autocommit(
    engine: Engine, values: dict[str, Any], sensor_codes: Sequence[str], traces_f32: bytes
) -> int | None:
    """`insert_passage_if_new` for a single passage on PostgreSQL, without a session.

    The same statement, with the same bound values, as one autocommit transaction on a pooled
    connection's driver: nothing but the statement runs, and the session, its transaction and
    SQLAlchemy's execution context are not built for it. Its commit is done when this returns.
    Errors come out as SQLAlchemy's (`sqlalchemy.exc.DBAPIError.instance`: an `IntegrityError`
    for a bridge deleted meanwhile, an `OperationalError` for a lost connection, after which the
    pool starts afresh), as from a session.
    """
    compiled, bound = _new_passage_statement(engine.dialect, values, sensor_codes, traces_f32)
    pooled = engine.raw_connection()
    driver = cast(psycopg.Connection[Any], pooled.driver_connection)
    try:
        with _autocommit_while_idle(driver, pooled.invalidate):
            row = driver.execute(compiled.string, bound, prepare=True).fetchone()
    except psycopg.Error as exc:
        if isinstance(exc, psycopg.OperationalError):
            _drop_connections(engine, pooled, driver, exc)
        raise DBAPIError.instance(compiled.string, bound, exc, psycopg.Error, hide_parameters=True) from exc
    finally:
        pooled.close()
    return None if row is None else int(row[0])


class AsyncPassageWriter:
    """`insert_new_passage_autocommit` from the event loop: psycopg's async driver on a small
    pool of its own, so the loop serves other requests while PostgreSQL writes.

    A loop blocked in the driver for the round trip parsed no other body meanwhile, and on the
    2-core machine of the benchmarks each blocking wait also cost CPU of its own. Same statement,
    same bound values, same errors (SQLAlchemy's) as the blocking call. A request cancelled
    during the statement leaves its connection busy: the pool discards it (the statement may
    still commit, but nothing was acknowledged). Open and close it on the loop that uses it (the
    app's lifespan).
    """

    def __init__(self, engine: Engine, max_connections: int, timeout_s: float) -> None:
        self._dialect = engine.dialect
        self._pool = AsyncConnectionPool(
            engine.url.set(drivername="postgresql").render_as_string(hide_password=False),
            min_size=1,
            max_size=max_connections,
            timeout=timeout_s,
            kwargs={"autocommit": True, "options": POSTGRES_OPTIONS},
            open=False,
        )

    async def open(self) -> None:
        await self._pool.open()  # connects in the background: the first insert waits if need be

    async def close(self) -> None:
        await self._pool.close()

    async def insert_new_passage(
        self, values: dict[str, Any], sensor_codes: Sequence[str], traces_f32: bytes
    ) -> int | None:
        """The new passage's id, or None (nothing inserted) if its vendor id exists."""
        compiled, bound = _new_passage_statement(self._dialect, values, sensor_codes, traces_f32)
        try:
            async with self._pool.connection() as connection:
                cursor = await connection.execute(compiled.string, bound, prepare=True)
                row = await cursor.fetchone()
        except PoolTimeout as exc:
            raise SqlAlchemyTimeout(
                f"no connection to write the passage within {self._pool.timeout} s"
            ) from exc
        except psycopg.Error as exc:
            if isinstance(exc, psycopg.OperationalError):
                await self._pool.check()  # a restart took every idle connection too: drop them now
            raise DBAPIError.instance(
                compiled.string, bound, exc, psycopg.Error, hide_parameters=True
            ) from exc
        return None if row is None else int(row[0])


def _new_passage_statement(
    dialect: Any, values: dict[str, Any], sensor_codes: Sequence[str], traces_f32: bytes
) -> tuple[Any, dict[str, Any]]:
    """The passage-and-trace statement, compiled once, and its bound parameters."""
    if set(values) != _PASSAGE_VALUE_NAMES:
        raise ValueError(f"passage values must be exactly {sorted(_PASSAGE_VALUE_NAMES)}")
    trace = trace_columns(_strain_of(traces_f32, sensor_codes))
    compiled = compiled_once(_INSERT_PASSAGE_WITH_TRACE_PG, dialect)
    return compiled, bound_params(compiled, _pg_params(values, sensor_codes, trace))


def _strain_of(traces_f32: bytes, sensor_codes: Sequence[str]) -> NDArray[np.float32]:
    return np.frombuffer(traces_f32, dtype="<f4").reshape(len(sensor_codes), -1)


@contextmanager
def _autocommit_while_idle(driver: Any, invalidate: Callable[[], None]) -> Iterator[None]:
    """Run the block's one statement in autocommit when the connection has no transaction open.

    For ONE statement that is the same atomic transaction without the ``BEGIN`` and ``COMMIT``
    round trips, its commit done when it returns. Inside a transaction already begun, the block
    runs in that one. A connection left inside a transaction (broken) must never go back to the
    pool in autocommit: `invalidate` drops it.
    """
    own = driver is not None and driver.info.transaction_status == TransactionStatus.IDLE
    if own:
        driver.autocommit = True
    try:
        yield
    finally:
        if own:
            if driver.info.transaction_status == TransactionStatus.IDLE:
                driver.autocommit = False
            else:
                invalidate()


def _drop_connections(engine: Engine, pooled: PoolProxiedConnection, driver: Any, exc: psycopg.Error) -> None:
    """After a lost connection, none of the pool's may serve again: a server restart took them
    all, as a session's statement would conclude too (it invalidates the whole pool)."""
    disconnected = engine.dialect.is_disconnect(cast(Any, exc), driver, None)
    if pooled.is_valid:
        pooled.invalidate(exc)
    if disconnected:
        engine.dispose(close=False)  # a new pool; the old one's connections are dropped unused


def _insert_passage_with_trace_pg_once(
    connection: Connection, values: dict[str, Any], sensor_codes: Sequence[str], traces_f32: bytes
) -> Any:
    """Run the passage-and-trace statement in the session's connection; its first column (the
    new id) or None.

    Run as SQLAlchemy would run it (the same SQL, the columns' own bind processing, errors
    wrapped and broken connections invalidated by ``exec_driver_sql``), but compiled once rather
    than looked up by a cache key built from the statement's whole tree on every call.

    One round trip instead of three when the connection has no transaction open yet (the usual
    case: the route's unit of work holds nothing but this statement, which writes both rows): it
    runs in autocommit (`_autocommit_while_idle`; the unit of work's commit then has nothing to
    send). Inside a transaction already begun (a batch item's savepoint, a lookup before) it runs
    in that one. Measured with `bench/bench_ingest.py` (see the commit).
    """
    compiled, bound = _new_passage_statement(connection.dialect, values, sensor_codes, traces_f32)
    with _autocommit_while_idle(connection.connection.driver_connection, connection.invalidate):
        return connection.exec_driver_sql(compiled.string, bound).scalar_one_or_none()


def get_passage(session: Session, passage_id: int) -> Passage | None:
    return session.get(Passage, passage_id)


def dafs_by_passage(session: Session, passage_ids: Sequence[int]) -> dict[int, dict[str, float | None]]:
    """``{passage id: {sensor code: DAF}}`` for the given passages, in the bridge's sensor order."""
    if not passage_ids:
        return {}
    rows = session.execute(
        select(PassageDaf.passage_id, Sensor.code, PassageDaf.daf)
        .join(Sensor, Sensor.id == PassageDaf.sensor_id)
        .where(PassageDaf.passage_id.in_(list(passage_ids)))
        .order_by(PassageDaf.passage_id, Sensor.position)
    )
    result: dict[int, dict[str, float | None]] = defaultdict(dict)
    for passage_id, code, daf in rows:
        result[passage_id][code] = daf
    return dict(result)


def list_passages(
    session: Session,
    bridge_id: int,
    *,
    start: datetime | None,
    end: datetime | None,
    status: str | None,
    after_id: int | None,
    limit: int,
) -> list[Passage]:
    """Passages of a bridge by id (keyset: a page never repeats or skips a row when new
    passages arrive), filtered on ``start <= measured_at < end`` and status."""
    query = select(Passage).where(Passage.bridge_id == bridge_id).order_by(Passage.id).limit(limit)
    if start is not None:
        query = query.where(Passage.measured_at >= start)
    if end is not None:
        query = query.where(Passage.measured_at < end)
    if status is not None:
        query = query.where(Passage.status == status)
    if after_id is not None:
        query = query.where(Passage.id > after_id)
    return list(session.scalars(query))
