"""Dashboard fixtures: a bridge with healthy days, a baseline over them, then damaged days."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from datetime import datetime, timedelta

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from app.alerts import evaluation
from app.clock import utc_now
from app.config import Settings
from app.db.engine import unit_of_work
from app.db.models import Passage
from app.main import create_app
from app.worker.loop import Worker
from tests.conftest import Snapshots
from tests.factories import T0
from tests.synthetic import bridge_body, iso_z, passage_body

DAY = timedelta(days=1)


def post_fleet(
    client: TestClient,
    bridge_id: int,
    n: int,
    start: datetime,
    span: timedelta,
    *,
    prefix: str,
    seed: int,
    damage: float = 0.0,
) -> None:
    speeds = np.random.default_rng(seed).uniform(15.0, 16.5, size=n)
    bodies = [
        passage_body(
            f"{prefix}-{i}",
            start + span * i / n,
            float(v),
            damage=damage,
            dynamic_phase_rad=0.3 * (i % 7),
            decimals=3,
        )
        for i, v in enumerate(speeds)
    ]
    for chunk in range(0, n, 50):
        response = client.post(
            f"/v1/bridges/{bridge_id}/passages/batch", json={"passages": bodies[chunk : chunk + 50]}
        )
        assert response.status_code == 200, response.text


#: Rules of the alert story: (body, what the story makes of it).
ALERT_RULES = [
    {"name": "DI over 10 %", "indicator": "di_percent", "threshold": 10.0},  # firing, no_data, resolved
    {"name": "score auto", "indicator": "damage_score", "threshold": "auto"},  # firing, no_data, firing
    {"name": "group B DI", "indicator": "group_di_percent", "sensor_group": "B", "threshold": 10.0},
    {  # rejected share over 5 %: error
        "name": "rejections",
        "indicator": "di_percent",
        "threshold": 150.0,  # over any DI of the story: only the rejections move it
        "max_rejected_share": 0.05,
        "rejected_lookback_s": 90 * 86400,
    },
]


def _tick(client: TestClient, now: datetime) -> None:
    """The periodic evaluation (the delivery thread's tick, which no test app runs), at ``now``."""
    app = client.app
    with unit_of_work(app.state.session_factory) as session:  # type: ignore[attr-defined]
        evaluation.tick(session, now)


def drive_alerts(client: TestClient, bridge_id: int, rule_ids: list[int]) -> None:
    """Take the story's rules through every notified state, by the evaluation's own paths.

    The activation (before this) fired the DI, score and group rules on the damaged days. Two
    hours without a processed passage: no_data (and error for the rejections rule, once 6 of
    the 72 passages are marked rejected, as the worker does after its attempts). Back at the
    real time with the DI rule's trigger raised to 70 % (over the newest window's 68 %): the DI
    rule resolves, the others fire again.
    """
    app = client.app
    with unit_of_work(app.state.session_factory) as session:  # type: ignore[attr-defined]
        session.execute(
            update(Passage)
            .where(Passage.bridge_id == bridge_id)
            .where(Passage.vendor_passage_id.in_([f"later-{i}" for i in range(6)]))
            .values(status="rejected", last_error="marked by the dashboard story")
        )
    now = utc_now()
    _tick(client, now + timedelta(hours=2))
    response = client.patch(f"/v1/bridges/{bridge_id}/alert-rules/{rule_ids[0]}", json={"threshold": 70.0})
    assert response.status_code == 200, response.text
    _tick(client, now + timedelta(seconds=1))
    response = client.get(f"/v1/bridges/{bridge_id}/alerts?limit=1000")
    states = {e["to_state"] for e in response.json()["items"]}
    assert {"firing", "resolved", "no_data", "error"} <= states, states


def load_story(client: TestClient, *, alerts: bool = False) -> dict:
    """3 healthy days (the baseline), 1 healthy day after it, 2 damaged days; worker drained.

    With ``alerts`` the bridge also has :data:`ALERT_RULES`, created before the baseline is
    activated, and their events in every notified state (:func:`drive_alerts`)."""
    response = client.post("/v1/bridges", json=bridge_body("Dashboard bridge", min_passages_per_bin=1))
    assert response.status_code == 201, response.text
    bridge = response.json()
    bridge_id = bridge["id"]
    post_fleet(client, bridge_id, 36, T0, 3 * DAY, prefix="healthy", seed=1)
    post_fleet(client, bridge_id, 12, T0 + 3 * DAY, DAY, prefix="later", seed=2)
    post_fleet(client, bridge_id, 24, T0 + 4 * DAY, 2 * DAY, prefix="damaged", seed=3, damage=0.5)
    app = client.app
    assert Worker(app.state.session_factory, app.state.settings).drain() == 72  # type: ignore[attr-defined]
    rule_ids = []
    for rule in ALERT_RULES if alerts else []:
        response = client.post(f"/v1/bridges/{bridge_id}/alert-rules", json=rule)
        assert response.status_code == 201, response.text
        rule_ids.append(response.json()["id"])
    response = client.post(
        f"/v1/bridges/{bridge_id}/baselines",
        json={"name": "healthy days", "start": iso_z(T0), "end": iso_z(T0 + 3 * DAY), "activate": True},
    )
    assert response.status_code == 201, response.text
    bridge["baseline"] = response.json()
    if alerts:
        drive_alerts(client, bridge_id, rule_ids)
        bridge["rule_ids"] = rule_ids
    return bridge


def _loader(alerts: bool) -> Callable[[str], dict]:
    def load(database_url: str) -> dict:
        with TestClient(
            create_app(Settings(database_url=database_url)), raise_server_exceptions=True
        ) as client:
            return load_story(client, alerts=alerts)

    return load


#: The stories a test may ask for by fixture name: whether each has the alert rules and events.
STORIES = {"story": False, "alert_story": True}


@pytest.fixture
def story_copy(request: pytest.FixtureRequest, database_url: str, snapshots: Snapshots) -> tuple[str, dict]:
    """This test's own copy of the database of the story it asks for (loaded once per session and
    backend): its URL and the bridge."""
    (name,) = [name for name in STORIES if name in request.fixturenames]
    return snapshots.copy(request, database_url, f"web_{name}", _loader(STORIES[name]))


@pytest.fixture
def web_client(request: pytest.FixtureRequest, database_url: str) -> Iterator[TestClient]:
    """The dashboard on a fresh migrated database, or for a test that asks for ``story`` or
    ``alert_story``, on its copy of that story's database (the data :func:`load_story` would
    otherwise post and process for the test itself)."""
    if any(name in request.fixturenames for name in STORIES):
        database_url = request.getfixturevalue("story_copy")[0]
    with TestClient(create_app(Settings(database_url=database_url)), raise_server_exceptions=True) as client:
        yield client


@pytest.fixture
def story(web_client: TestClient, story_copy: tuple[str, dict]) -> dict:
    """:func:`load_story`'s bridge; ``web_client`` is on this test's copy of its database."""
    return story_copy[1]


@pytest.fixture
def alert_story(web_client: TestClient, story_copy: tuple[str, dict]) -> dict:
    """:func:`load_story`'s bridge with the alert rules and events; ``web_client`` is on this
    test's copy of its database."""
    return story_copy[1]
