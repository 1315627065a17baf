"""API fixtures: a TestClient on a fresh migrated database (SQLite and PostgreSQL)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.main import create_app
from tests.synthetic import bridge_body

ClientFactory = Callable[..., TestClient]


@pytest.fixture
def make_client(database_url: str) -> Iterator[ClientFactory]:
    """Build clients with setting overrides (e.g. small body limits); all closed at teardown."""
    clients: list[TestClient] = []

    def build(**overrides: object) -> TestClient:
        settings = Settings(database_url=database_url, **overrides)  # type: ignore[arg-type]
        client = TestClient(create_app(settings), raise_server_exceptions=False)
        client.__enter__()
        clients.append(client)
        return client

    yield build
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client: ClientFactory) -> TestClient:
    return make_client()


@pytest.fixture
def bridge(client: TestClient) -> dict:
    """The synthetic 20 m bridge with its 15 sensors, registered."""
    response = client.post("/v1/bridges", json=bridge_body())
    assert response.status_code == 201, response.text
    return response.json()
