"""Probes: /healthz says the process is up, /readyz that the database is usable."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from fastapi.testclient import TestClient

from app.config import Settings
from app.logs import JsonFormatter
from app.main import create_app


def test_healthz_and_readyz_on_a_migrated_database(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json()["status"] == "ready" and ready.json()["revision"]


def test_readyz_is_503_before_migrations(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'empty.sqlite3'}")
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        assert client.get("/healthz").status_code == 200
        response = client.get("/readyz")
    assert response.status_code == 503
    assert response.headers["content-type"].startswith("application/problem+json")
    assert "shm migrate" in response.json()["detail"]


def test_readyz_is_503_when_the_database_is_unreachable() -> None:
    # Port 9 (discard) on loopback: nothing listens, the connection is refused at once.
    settings = Settings(database_url="postgresql+psycopg://postgres@127.0.0.1:9/none?connect_timeout=2")
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        response = client.get("/readyz")
    assert response.status_code == 503
    assert "unreachable" in response.json()["detail"]
    assert "postgres@" not in response.text  # no connection string, and so no secret, in the answer


def test_json_logs_carry_extra_fields() -> None:
    record = logging.LogRecord("shm", logging.INFO, __file__, 1, "batch processed", None, None)
    record.claimed = 25
    entry = json.loads(JsonFormatter().format(record))
    assert entry["message"] == "batch processed" and entry["claimed"] == 25 and entry["level"] == "info"


def test_a_locked_database_answers_503_with_retry_after(sqlite_url: str) -> None:
    import sqlite3

    from tests.synthetic import bridge_body

    settings = Settings(database_url=sqlite_url, sqlite_busy_timeout_ms=200)
    holder = sqlite3.connect(sqlite_url.removeprefix("sqlite:///"), isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another writer holds the lock
    try:
        with TestClient(create_app(settings), raise_server_exceptions=False) as client:
            response = client.post("/v1/bridges", json=bridge_body())
            assert response.status_code == 503, response.text
            assert response.headers["retry-after"] == "5"
            assert client.get("/readyz").status_code == 200  # readers do not wait for the writer
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        assert client.post("/v1/bridges", json=bridge_body()).status_code == 201
