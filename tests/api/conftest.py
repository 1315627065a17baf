"""API fixtures: a TestClient on a fresh migrated database (SQLite and PostgreSQL)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.main import create_app
from tests.conftest import Snapshots
from tests.synthetic import bridge_body

ClientFactory = Callable[..., TestClient]


@pytest.fixture
def loaded_copy(request: pytest.FixtureRequest, database_url: str, snapshots: Snapshots) -> tuple[str, dict]:
    """This test's own copy of the database :func:`tests.api.test_damage_api.load_damage_days`
    loads (once per session and backend): its URL and the bridge."""
    from tests.api.test_damage_api import load_damage_days

    return snapshots.copy(request, database_url, "api_damage_days", load_damage_days)


@pytest.fixture
def api_database_url(request: pytest.FixtureRequest, database_url: str) -> str:
    """The clients' database: a fresh migrated one, or for a test that asks for ``loaded``, its
    copy of the loaded one (the same data the test would otherwise post and process itself)."""
    if "loaded" in request.fixturenames:
        url: str = request.getfixturevalue("loaded_copy")[0]
        return url
    return database_url


@pytest.fixture
def make_client(api_database_url: str) -> Iterator[ClientFactory]:
    """Build clients with setting overrides (e.g. small body limits); all closed at teardown."""
    clients: list[TestClient] = []

    def build(**overrides: object) -> TestClient:
        settings = Settings(database_url=api_database_url, **overrides)  # type: ignore[arg-type]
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


@pytest.fixture
def loaded(client: TestClient, loaded_copy: tuple[str, dict]) -> dict:
    """3 healthy days (baseline), 1 more healthy day, 1 damaged day: 240 passages, processed;
    no baseline yet. The bridge; ``client`` is on this test's copy of that database."""
    return loaded_copy[1]
