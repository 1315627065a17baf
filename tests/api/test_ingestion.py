"""Ingestion of single passages: 202 after commit, stored bytes, retries, conflicts."""

from __future__ import annotations

import asyncio
from datetime import timedelta

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, select

from app.db.models import Passage
from app.db.trace_codec import DEFAULT_STEP_MICROSTRAIN
from tests.api.helpers import MEASURED_AT, at, count_rows, stored_trace
from tests.synthetic import SENSORS, bridge_body, passage_body


def post(client: TestClient, bridge: dict, body: dict):
    return client.post(f"/v1/bridges/{bridge['id']}/passages", json=body)


def test_accepted_passage_is_202_queued_and_its_floats_are_stored_within_half_a_step(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    body = passage_body("truck-1", MEASURED_AT, 22.4, decimals=6, noise_microstrain=0.5, seed=3)
    response = post(client, bridge, body)
    assert response.status_code == 202, response.text
    accepted = response.json()
    assert response.headers["location"] == f"/v1/passages/{accepted['id']}"
    assert accepted["status"] == "queued"
    assert accepted["attempts"] == 0
    assert accepted["passage_id"] == "truck-1"
    assert accepted["missing_sensors"] == []
    assert accepted["daf"] is None
    n_samples = len(body["strain_microstrain"]["A1"])
    assert accepted["n_samples"] == n_samples

    codes, stored = stored_trace(database_url, accepted["id"])
    assert codes == [s.code for s in SENSORS]
    assert stored.shape == (len(codes), n_samples)
    sent = np.array([body["strain_microstrain"][c] for c in codes], dtype=np.float32)
    # Stored compressed: within half the quantisation step of the float32 values sent.
    assert np.all(np.abs(stored - sent) <= DEFAULT_STEP_MICROSTRAIN / 2)


def test_missing_sensor_is_recorded_and_trace_rows_follow_bridge_order(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    body = passage_body("truck-2", MEASURED_AT, 20.0, omit_sensors=("A3", "C5"))
    # The vendor may send codes in any order: storage follows the bridge's order.
    body["strain_microstrain"] = dict(reversed(list(body["strain_microstrain"].items())))
    response = post(client, bridge, body)
    assert response.status_code == 202
    assert response.json()["missing_sensors"] == ["A3", "C5"]
    codes, stored = stored_trace(database_url, response.json()["id"])
    assert codes == [s.code for s in SENSORS if s.code not in ("A3", "C5")]
    assert stored.shape[0] == 13
    sent_b1 = np.float32(body["strain_microstrain"]["B1"])
    assert np.all(np.abs(stored[codes.index("B1")] - sent_b1) <= DEFAULT_STEP_MICROSTRAIN / 2)


def test_measured_at_with_offset_is_stored_in_utc(client: TestClient, bridge: dict) -> None:
    body = passage_body("truck-3", "2026-12-01T09:15:02.120+01:00", 20.0)
    response = post(client, bridge, body)
    assert response.status_code == 202
    assert response.json()["measured_at"] == "2026-12-01T08:15:02.120000Z"


def test_retry_with_same_body_is_200_same_passage_and_stores_nothing_twice(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    body = passage_body("truck-4", MEASURED_AT, 21.0)
    first = post(client, bridge, body)
    # Equal after validation: the same instant in another zone, defaults spelt out.
    retry_body = body | {
        "measured_at": "2026-12-01T03:15:02.120-05:00",
        "multiple_presence": False,
        "speed_m_s": 21,
    }
    retry_body = dict(reversed(list(retry_body.items())))  # key order is not part of the body
    retry = post(client, bridge, retry_body)
    assert (first.status_code, retry.status_code) == (202, 200)
    assert retry.json()["id"] == first.json()["id"]
    assert retry.headers["location"] == first.headers["location"]
    assert count_rows(database_url) == (1, 1)


def test_same_passage_id_with_other_body_is_409_naming_the_existing(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    body = passage_body("truck-5", MEASURED_AT, 21.0)
    first = post(client, bridge, body).json()
    changed = passage_body("truck-5", MEASURED_AT, 21.0)
    changed["strain_microstrain"]["B3"][100] += 0.001
    response = post(client, bridge, changed)
    assert response.status_code == 409
    problem = response.json()
    assert problem["existing_passage_id"] == first["id"]
    assert problem["existing_location"] == f"/v1/passages/{first['id']}"
    assert response.headers["location"] == f"/v1/passages/{first['id']}"
    assert count_rows(database_url) == (1, 1)


def test_same_passage_id_on_another_bridge_is_a_new_passage(client: TestClient, bridge: dict) -> None:
    from tests.synthetic import bridge_body

    other = client.post("/v1/bridges", json=bridge_body("other bridge")).json()
    body = passage_body("truck-6", MEASURED_AT, 21.0)
    assert post(client, bridge, body).status_code == 202
    assert post(client, other, body).status_code == 202


def test_get_queued_passage(client: TestClient, bridge: dict) -> None:
    body = passage_body("truck-7", MEASURED_AT, 18.5, temperature_c=-3.5, lane=2)
    body["multiple_presence"] = True
    location = post(client, bridge, body).headers["location"]
    shown = client.get(location)
    assert shown.status_code == 200
    passage = shown.json()
    assert passage["status"] == "queued"
    assert passage["reason"] is None
    assert passage["speed_m_s"] == 18.5
    assert passage["axle_weights_kn"] == body["axle_weights_kn"]
    assert passage["temperature_c"] == -3.5 and passage["lane"] == 2
    assert passage["multiple_presence"] is True
    assert passage["vehicle_class"] is None and passage["velocity_bin"] is None and passage["daf"] is None
    assert client.get("/v1/passages/123456").status_code == 404


def test_processed_passage_shows_daf_per_sensor_code(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    """The worker's result, written here directly, is what GET shows."""
    from sqlalchemy.orm import Session

    from app.db.models import PassageDaf, Sensor

    passage_id = post(client, bridge, passage_body("truck-8", MEASURED_AT, 20.0)).json()["id"]
    engine = create_engine(database_url)
    with Session(engine) as session, session.begin():
        passage = session.get(Passage, passage_id)
        passage.status, passage.vehicle_class, passage.velocity_bin = "processed", "1+1+3", 66
        passage.window_start = MEASURED_AT.replace(hour=0, minute=0, second=0, microsecond=0)
        sensors = session.scalars(select(Sensor).order_by(Sensor.position)).all()
        for k, sensor in enumerate(sensors):
            session.add(
                PassageDaf(passage_id=passage_id, sensor_id=sensor.id, daf=None if k == 0 else 1.0 + k / 64)
            )
    engine.dispose()
    shown = client.get(f"/v1/passages/{passage_id}").json()
    assert shown["status"] == "processed"
    assert shown["vehicle_class"] == "1+1+3" and shown["velocity_bin"] == 66
    assert shown["window_start"] == "2026-12-01T00:00:00Z"
    assert list(shown["daf"]) == [s.code for s in SENSORS]
    assert shown["daf"]["A1"] is None and shown["daf"]["A2"] == 1.015625 and shown["daf"]["C5"] == 1.21875


def test_202_is_sent_only_after_the_commit(client: TestClient, bridge: dict, database_url: str) -> None:
    """At the moment the response starts, a new connection already sees passage and trace."""
    seen_at_response_start: list[tuple[int, int]] = []
    inner = client.app

    async def probing_app(scope, receive, send):  # type: ignore[no-untyped-def]
        async def probing_send(message):  # type: ignore[no-untyped-def]
            if message["type"] == "http.response.start" and message["status"] == 202:
                seen_at_response_start.append(await asyncio.to_thread(count_rows, database_url))
            await send(message)

        await inner(scope, receive, probing_send)

    with TestClient(probing_app) as probing_client:
        response = probing_client.post(
            f"/v1/bridges/{bridge['id']}/passages", json=passage_body("truck-9", MEASURED_AT, 20.0)
        )
    assert response.status_code == 202
    assert seen_at_response_start == [(1, 1)]


def test_passages_in_the_near_future_are_accepted(client: TestClient, bridge: dict) -> None:
    from datetime import UTC, datetime

    soon = datetime.now(UTC) + timedelta(seconds=60)
    assert post(client, bridge, passage_body("truck-10", soon, 20.0)).status_code == 202
    assert post(client, bridge, passage_body("truck-11", at(-86400 * 365), 20.0)).status_code == 202


def test_passage_for_a_bridge_removed_behind_the_api_is_404_not_500(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    """The sensor codes are cached per bridge; the foreign key still catches a vanished bridge."""
    from sqlalchemy import text

    assert post(client, bridge, passage_body("before", MEASURED_AT, 20.0)).status_code == 202
    engine = create_engine(database_url)
    with engine.begin() as connection:
        connection.execute(text("DELETE FROM passage_traces"))
        connection.execute(text("DELETE FROM passages"))
        connection.execute(text("DELETE FROM bridges"))
    engine.dispose()
    for _ in range(2):  # the first answer drops the cache entry, the second looks the bridge up
        response = post(client, bridge, passage_body("after", MEASURED_AT, 20.0))
        assert response.status_code == 404, response.text
    assert count_rows(database_url) == (0, 0)


def test_a_small_passage_is_stored_on_the_event_loop_and_a_large_one_in_a_thread(
    make_client, database_url: str, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    """Both paths store the same passage and answer alike; which one runs is chosen by size
    (PostgreSQL only: SQLite always takes the thread)."""
    import app.api.passages as passages_route

    hops: list[str] = []
    real_work, real_loop_work = passages_route._ingest_and_commit, passages_route._ingest_on_event_loop

    def recorded_work(*args, **kwargs):  # type: ignore[no-untyped-def]
        hops.append("loop" if _in_event_loop_thread() else "thread")
        return real_work(*args, **kwargs)

    async def recorded_loop_work(*args, **kwargs):  # type: ignore[no-untyped-def]
        hops.append("loop")
        return await real_loop_work(*args, **kwargs)

    monkeypatch.setattr(passages_route, "_ingest_and_commit", recorded_work)
    monkeypatch.setattr(passages_route, "_ingest_on_event_loop", recorded_loop_work)
    n_samples = len(passage_body("probe", MEASURED_AT, 20.0)["strain_microstrain"]["A1"]) * len(SENSORS)
    stored = []
    for limit in (n_samples, n_samples - 1, 0):
        client = make_client(ingest_on_event_loop_max_samples=limit)
        bridge = client.post("/v1/bridges", json=bridge_body(f"paths {limit}")).json()
        body = passage_body("same", MEASURED_AT, 20.0, decimals=6, noise_microstrain=0.5, seed=4)
        response = post(client, bridge, body)
        assert response.status_code == 202, response.text
        assert post(client, bridge, body).status_code == 200  # a retry, on the same path
        other = post(client, bridge, passage_body("other", MEASURED_AT, 20.0, decimals=6, seed=6))
        assert other.status_code == 202, other.text  # the bridge cached: the session-free insert
        stored.append(stored_trace(database_url, response.json()["id"]))
    on_loop = "loop" if database_url.startswith("postgresql") else "thread"
    assert hops == [on_loop] * 3 + ["thread"] * 6
    assert all(codes == stored[0][0] and np.array_equal(trace, stored[0][1]) for codes, trace in stored)


def _in_event_loop_thread() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


def _stored_rows(database_url: str, passage_id: int) -> tuple[dict, dict]:
    """The passage row and its trace row as column dicts, without what differs by design."""
    from sqlalchemy import text

    engine = create_engine(database_url)
    try:
        with engine.connect() as connection:
            passage = connection.execute(text("SELECT * FROM passages WHERE id = :id"), {"id": passage_id})
            trace = connection.execute(
                text("SELECT * FROM passage_traces WHERE passage_id = :id"), {"id": passage_id}
            )
            passage_row, trace_row = dict(passage.one()._mapping), dict(trace.one()._mapping)
    finally:
        engine.dispose()
    for differs in ("id", "bridge_id", "received_at", "passage_id"):
        passage_row.pop(differs, None)
        trace_row.pop(differs, None)
    return passage_row, trace_row


def test_a_new_passage_is_stored_without_a_session_as_a_session_stores_it(
    client: TestClient, database_url: str, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    """On PostgreSQL, a new passage of a cached bridge takes one autocommit statement without a
    session (awaited on the event loop); its rows and its answer are those of the session path,
    which SQLite, a first passage (the bridge not cached yet) and a retry take."""
    from app.services import ingestion

    outcomes: list[tuple[str, bool]] = []
    real_ingest_new, real_ingest_new_async = ingestion.ingest_new_passage, ingestion.ingest_new_passage_async

    def recorded(*args, **kwargs):  # type: ignore[no-untyped-def]
        outcome = real_ingest_new(*args, **kwargs)
        outcomes.append(("blocking", outcome is not None))
        return outcome

    async def recorded_async(*args, **kwargs):  # type: ignore[no-untyped-def]
        outcome = await real_ingest_new_async(*args, **kwargs)
        outcomes.append(("awaited", outcome is not None))
        return outcome

    async def never(*args, **kwargs):  # type: ignore[no-untyped-def]
        return None

    monkeypatch.setattr(ingestion, "ingest_new_passage", recorded)
    monkeypatch.setattr(ingestion, "ingest_new_passage_async", recorded_async)
    fast, slow = (client.post("/v1/bridges", json=bridge_body(name)).json() for name in ("fast", "slow"))
    body = passage_body("same", MEASURED_AT, 21.0, decimals=6, noise_microstrain=0.5, seed=5)
    warm_up = passage_body("warm-up", MEASURED_AT, 20.0)
    assert post(client, fast, warm_up).status_code == 202  # caches the bridge's sensors
    fast_answer = post(client, fast, body)
    retry = post(client, fast, body)
    with monkeypatch.context() as without_fast_path:
        without_fast_path.setattr(ingestion, "ingest_new_passage", lambda *args, **kwargs: None)
        without_fast_path.setattr(ingestion, "ingest_new_passage_async", never)
        assert post(client, slow, warm_up).status_code == 202
        slow_answer = post(client, slow, body)

    if database_url.startswith("postgresql"):  # small passages: on the event loop
        assert outcomes == [("awaited", False), ("awaited", True), ("awaited", False)]
    else:  # SQLite: in a thread, always the session's path
        assert outcomes == [("blocking", False)] * 3
    assert (fast_answer.status_code, retry.status_code, slow_answer.status_code) == (202, 200, 202)
    assert retry.json() == fast_answer.json()
    fast_read, slow_read = fast_answer.json(), slow_answer.json()
    for differs in ("id", "bridge_id", "received_at"):
        fast_read.pop(differs)
        slow_read.pop(differs)
    assert fast_read == slow_read
    assert _stored_rows(database_url, fast_answer.json()["id"]) == _stored_rows(
        database_url, slow_answer.json()["id"]
    )
    assert count_rows(database_url) == (4, 4)


@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)  # SQLite has no connection to lose
def test_a_lost_database_connection_is_503_and_the_next_passage_is_stored(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    """Every pooled connection killed (a database restart): the passage that meets a dead one
    gets 503 with Retry-After (its outcome indeterminate, so a retry is safe) and the pool starts
    afresh, so the next passage is stored."""
    from sqlalchemy import text

    assert post(client, bridge, passage_body("before", MEASURED_AT, 20.0)).status_code == 202
    engine = create_engine(database_url)
    with engine.connect() as connection:
        killed = connection.scalar(
            text(
                "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                "WHERE datname = current_database() AND pid <> pg_backend_pid()"
            )
        )
    engine.dispose()
    assert killed >= 1
    lost = post(client, bridge, passage_body("lost", MEASURED_AT, 20.0))
    assert lost.status_code == 503, lost.text
    assert lost.headers["retry-after"] and lost.json()["status"] == 503
    assert post(client, bridge, passage_body("after", MEASURED_AT, 20.0)).status_code == 202
    assert post(client, bridge, passage_body("lost", MEASURED_AT, 20.0)).status_code == 202  # the retry
    assert count_rows(database_url) == (3, 3)
