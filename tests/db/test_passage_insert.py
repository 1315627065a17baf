"""The passage-and-trace insert on PostgreSQL: one statement, committed alone or in the caller's
transaction, and never a pooled connection left in autocommit."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest
from sqlalchemy import Engine, func, select
from sqlalchemy.exc import IntegrityError

from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import Passage, PassageTrace
from app.db.repositories import passages as repo
from tests.factories import make_bridge

CODES = ["A1", "A2"]


@pytest.fixture
def engine(postgres_url: str) -> Any:
    engine = build_engine(postgres_url, pool_size=1)  # one connection: every unit reuses it
    yield engine
    engine.dispose()


def _values(bridge_id: int, vendor_id: str) -> dict[str, Any]:
    now = datetime.now(UTC)
    return {
        "bridge_id": bridge_id,
        "vendor_passage_id": vendor_id,
        "body_sha256": "0" * 64,
        "measured_at": now,
        "received_at": now,
        "speed_m_s": 20.0,
        "axle_weights_kn": [50.0, 60.0],
        "axle_spacings_m": [4.0],
        "sampling_rate_hz": 500.0,
        "n_samples": 3,
        "missing_sensors": [],
        "temperature_c": None,
        "lane": 1,
        "multiple_presence": False,
        "status": "queued",
        "attempts": 0,
    }


TRACES = np.array([[1.0, 2.5, -3.0], [0.5, 0.25, 4.0]], dtype="<f4").tobytes()


def _stored(engine: Engine) -> tuple[int, int]:
    with unit_of_work(session_factory(engine), read_only=True) as session:
        return (
            session.scalar(select(func.count()).select_from(Passage)) or 0,
            session.scalar(select(func.count()).select_from(PassageTrace)) or 0,
        )


def _pooled_autocommit(engine: Engine) -> bool:
    with engine.connect() as connection:
        return bool(connection.connection.driver_connection.autocommit)  # type: ignore[union-attr]


def test_alone_in_its_unit_it_is_committed_by_itself_and_the_pool_stays_transactional(
    engine: Engine,
) -> None:
    factory = session_factory(engine)
    with unit_of_work(factory) as session:
        bridge_id = make_bridge(session).id
    with unit_of_work(factory) as session:
        new_id = repo.insert_passage_if_new(session, _values(bridge_id, "p1"), CODES, TRACES)
        assert new_id is not None
        # One statement in autocommit: both rows are committed before the unit's commit.
        assert _stored_elsewhere(engine) == (1, 1)
    assert _stored(engine) == (1, 1)
    assert not _pooled_autocommit(engine)
    with unit_of_work(factory) as session:  # the same vendor id: nothing inserted, None
        assert repo.insert_passage_if_new(session, _values(bridge_id, "p1"), CODES, TRACES) is None
    assert _stored(engine) == (1, 1)


def _stored_elsewhere(engine: Engine) -> tuple[int, int]:
    # Another connection than the pool's one, which the unit holds.
    other = build_engine(str(engine.url.render_as_string(hide_password=False)), pool_size=1)
    try:
        return _stored(other)
    finally:
        other.dispose()


def test_inside_a_begun_transaction_it_is_part_of_it(engine: Engine) -> None:
    factory = session_factory(engine)
    with unit_of_work(factory) as session:
        bridge_id = make_bridge(session).id
    with pytest.raises(RuntimeError), unit_of_work(factory) as session:
        repo.sensor_codes(session, bridge_id)  # a read first: the transaction has begun
        assert repo.insert_passage_if_new(session, _values(bridge_id, "p2"), CODES, TRACES) is not None
        raise RuntimeError("roll back")
    assert _stored(engine) == (0, 0)
    assert not _pooled_autocommit(engine)


def test_a_failed_statement_leaves_the_connection_transactional(engine: Engine) -> None:
    factory = session_factory(engine)
    with pytest.raises(IntegrityError), unit_of_work(factory) as session:  # no such bridge
        repo.insert_passage_if_new(session, _values(2_000_000, "p3"), CODES, TRACES)
    assert not _pooled_autocommit(engine)
    assert _stored(engine) == (0, 0)


def test_traces_are_stored_out_of_line_without_a_second_compression(engine: Engine) -> None:
    """The traces come zstd-compressed: PostgreSQL must not try pglz on them again (migration 0016)."""
    with engine.connect() as connection:
        storage = connection.exec_driver_sql(
            "SELECT attstorage FROM pg_attribute"
            " WHERE attrelid = 'passage_traces'::regclass AND attname = 'strain_encoded'"
        ).scalar_one()
    assert storage == "e"  # EXTERNAL: out of line, as it is


def test_without_a_session_it_is_committed_alone_and_the_pool_stays_transactional(engine: Engine) -> None:
    factory = session_factory(engine)
    with unit_of_work(factory) as session:
        bridge_id = make_bridge(session).id
    new_id = repo.insert_new_passage_autocommit(engine, _values(bridge_id, "s1"), CODES, TRACES)
    assert new_id is not None and _stored_elsewhere(engine) == (1, 1)
    assert not _pooled_autocommit(engine)
    assert repo.insert_new_passage_autocommit(engine, _values(bridge_id, "s1"), CODES, TRACES) is None
    with unit_of_work(factory) as session:
        trace = session.get(PassageTrace, new_id)
        assert trace is not None
        np.testing.assert_array_equal(
            repo.decode_trace_row(trace, 3), np.frombuffer(TRACES, dtype="<f4").reshape(2, 3)
        )
    with pytest.raises(IntegrityError):  # no such bridge: SQLAlchemy's error, as from a session
        repo.insert_new_passage_autocommit(engine, _values(2_000_000, "s2"), CODES, TRACES)
    assert not _pooled_autocommit(engine)
    assert _stored(engine) == (1, 1)
    with pytest.raises(ValueError, match="exactly"):
        repo.insert_new_passage_autocommit(
            engine, {**_values(bridge_id, "s3"), "lane": None, "x": 1}, CODES, TRACES
        )


def test_without_a_session_a_lost_connection_empties_the_pool(postgres_url: str) -> None:
    """A restart kills every pooled connection: the statement that meets one raises SQLAlchemy's
    OperationalError, and the next one gets a live connection, not the next dead one."""
    from sqlalchemy.exc import OperationalError

    engine = build_engine(postgres_url, pool_size=3)
    try:
        with unit_of_work(session_factory(engine)) as session:
            bridge_id = make_bridge(session).id
        held = [engine.connect() for _ in range(3)]  # three connections in the pool
        for connection in held:
            connection.close()
        killer = build_engine(postgres_url, pool_size=1)
        with killer.connect() as connection:
            killed = connection.exec_driver_sql(
                "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                "WHERE datname = current_database() AND pid <> pg_backend_pid()"
            ).scalar_one()
        killer.dispose()
        assert killed >= 3
        with pytest.raises(OperationalError):
            repo.insert_new_passage_autocommit(engine, _values(bridge_id, "k1"), CODES, TRACES)
        assert repo.insert_new_passage_autocommit(engine, _values(bridge_id, "k1"), CODES, TRACES) is not None
        assert _stored(engine) == (1, 1)
    finally:
        engine.dispose()


def test_the_event_loop_writer_stores_as_the_blocking_call_and_recovers_from_a_restart(
    postgres_url: str,
) -> None:
    """`AsyncPassageWriter`: the same rows as `insert_new_passage_autocommit`, None for a vendor
    id that exists, SQLAlchemy's errors; and after every backend is killed, one statement fails
    and the next gets a live connection, not one of the dead idle ones."""
    import asyncio

    from sqlalchemy.exc import OperationalError

    engine = build_engine(postgres_url, pool_size=1)
    with unit_of_work(session_factory(engine)) as session:
        bridge_id = make_bridge(session).id

    async def scenario() -> None:
        writer = repo.AsyncPassageWriter(engine, max_connections=3, timeout_s=5.0)
        await writer.open()
        try:
            ids = await asyncio.gather(
                *(writer.insert_new_passage(_values(bridge_id, f"a{k}"), CODES, TRACES) for k in range(3))
            )
            assert all(isinstance(i, int) for i in ids) and len(set(ids)) == 3
            assert await writer.insert_new_passage(_values(bridge_id, "a0"), CODES, TRACES) is None
            with pytest.raises(IntegrityError):
                await writer.insert_new_passage(_values(2_000_000, "a9"), CODES, TRACES)
            _kill_other_backends(postgres_url)
            with pytest.raises(OperationalError):
                await writer.insert_new_passage(_values(bridge_id, "k1"), CODES, TRACES)
            assert await writer.insert_new_passage(_values(bridge_id, "k1"), CODES, TRACES) is not None
        finally:
            await writer.close()

    try:
        asyncio.run(scenario())
        engine.dispose()  # its own connection was killed with the others
        assert _stored(engine) == (4, 4)
        with unit_of_work(session_factory(engine)) as session:
            trace = session.get(PassageTrace, min(_ids(engine)))
            assert trace is not None
            np.testing.assert_array_equal(
                repo.decode_trace_row(trace, 3), np.frombuffer(TRACES, dtype="<f4").reshape(2, 3)
            )
    finally:
        engine.dispose()


def _ids(engine: Engine) -> list[int]:
    with unit_of_work(session_factory(engine), read_only=True) as session:
        return list(session.scalars(select(Passage.id)))


def _kill_other_backends(postgres_url: str) -> int:
    killer = build_engine(postgres_url, pool_size=1)
    try:
        with killer.connect() as connection:
            return int(
                connection.exec_driver_sql(
                    "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                    "WHERE datname = current_database() AND pid <> pg_backend_pid()"
                ).scalar_one()
            )
    finally:
        killer.dispose()


def test_the_event_loop_writer_gives_sqlalchemys_timeout_when_its_connections_are_held(
    postgres_url: str,
) -> None:
    """A statement hung in PostgreSQL (here: waiting on a lock of the bridge row) holds its
    connection; once all are held, the next passage waits `timeout_s` and gets SQLAlchemy's
    TimeoutError, which the API answers with 503 as for its own pool."""
    import asyncio

    from sqlalchemy import text
    from sqlalchemy.exc import TimeoutError as PoolTimeout

    from app.api.problems import PoolTimeout as AnsweredWith503

    assert PoolTimeout is AnsweredWith503
    engine = build_engine(postgres_url, pool_size=2)
    with unit_of_work(session_factory(engine)) as session:
        bridge_id = make_bridge(session).id

    async def scenario(locker: Any) -> None:
        writer = repo.AsyncPassageWriter(engine, max_connections=1, timeout_s=0.3)
        await writer.open()
        try:
            hung = asyncio.create_task(writer.insert_new_passage(_values(bridge_id, "h1"), CODES, TRACES))
            await asyncio.sleep(0.5)  # the insert holds the one connection, waiting on the lock
            assert not hung.done()
            with pytest.raises(PoolTimeout):
                await writer.insert_new_passage(_values(bridge_id, "h2"), CODES, TRACES)
            locker.rollback()  # the lock goes: the hung insert completes
            assert isinstance(await asyncio.wait_for(hung, 5.0), int)
        finally:
            await writer.close()

    try:
        with engine.connect() as locker:
            locker.execute(text("SELECT id FROM bridges WHERE id = :id FOR UPDATE"), {"id": bridge_id})
            asyncio.run(scenario(locker))
        assert _stored(engine) == (1, 1)
    finally:
        engine.dispose()
