"""The whole pipeline over HTTP: passages in, worker, baseline, DI windows and pattern out."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.db.models import Bridge
from app.main import create_app
from app.worker.loop import Worker
from tests.factories import T0
from tests.scratch import di_from_scratch
from tests.synthetic import bridge_body, iso_z, passage_body

DAY = timedelta(days=1)


def post_fleet(
    client: TestClient,
    bridge_id: int,
    n: int,
    start,
    span: timedelta,
    *,  # type: ignore[no-untyped-def]
    prefix: str,
    seed: int,
    damage: float = 0.0,
) -> None:
    speeds = np.random.default_rng(seed).uniform(15.0, 18.0, size=n)
    bodies = [
        passage_body(
            f"{prefix}-{i}",
            start + span * i / n,
            float(v),
            damage=damage,
            dynamic_phase_rad=0.3 * (i % 7),
            decimals=4,
        )
        for i, v in enumerate(speeds)
    ]
    for chunk in range(0, n, 50):
        response = client.post(
            f"/v1/bridges/{bridge_id}/passages/batch", json={"passages": bodies[chunk : chunk + 50]}
        )
        assert response.status_code == 200, response.text
        assert {item["status_code"] for item in response.json()["results"]} == {202}


def drain(client: TestClient) -> int:
    app = client.app
    return Worker(app.state.session_factory, app.state.settings).drain()


def load_damage_days(database_url: str) -> dict:
    """3 healthy days (baseline), 1 more healthy day, 1 damaged day: 240 passages, processed.

    The ``loaded`` fixture's data (tests/api/conftest.py), loaded once per backend and copied
    for each test."""
    with TestClient(create_app(Settings(database_url=database_url))) as client:
        response = client.post("/v1/bridges", json=bridge_body())
        assert response.status_code == 201, response.text
        bridge: dict = response.json()
        bridge_id = bridge["id"]
        post_fleet(client, bridge_id, 120, T0, 3 * DAY, prefix="healthy", seed=1)
        post_fleet(client, bridge_id, 60, T0 + 3 * DAY, DAY, prefix="later", seed=2)
        post_fleet(client, bridge_id, 60, T0 + 4 * DAY, DAY, prefix="damaged", seed=3, damage=0.5)
        assert drain(client) == 240
    return bridge


def test_damage_index_rises_with_damage_and_equals_scratch(client: TestClient, loaded: dict) -> None:
    bridge_id = loaded["id"]
    before = client.get(f"/v1/bridges/{bridge_id}/damage-index").json()
    assert before["baseline"] is None
    assert [w["di_percent"] for w in before["windows"]] == [None] * 5
    assert sum(w["n_passages"] for w in before["windows"]) == 240

    response = client.post(
        f"/v1/bridges/{bridge_id}/baselines",
        json={"name": "healthy 2026-12", "start": iso_z(T0), "end": iso_z(T0 + 3 * DAY), "activate": True},
    )
    assert response.status_code == 201, response.text
    baseline = response.json()
    assert baseline["vehicle_class"] == "1+1+3" and baseline["n_passages"] == 120 and baseline["active"]
    assert response.headers["location"] == f"/v1/bridges/{bridge_id}/baselines/{baseline['id']}"

    windows = client.get(f"/v1/bridges/{bridge_id}/damage-index").json()
    assert windows["baseline"]["id"] == baseline["id"]
    di = [w["di_percent"] for w in windows["windows"]]
    assert all(value is not None for value in di)
    assert di[4] > 3 * di[3]  # the damaged day against a healthy day outside the baseline
    assert (
        windows["windows"][4]["di_by_group_percent"]["C"] > windows["windows"][4]["di_by_group_percent"]["A"]
    )
    assert 0 < windows["windows"][4]["coverage"] <= 1

    factory = client.app.state.session_factory
    with factory() as session:
        scratch = di_from_scratch(session, session.get(Bridge, bridge_id), baseline["id"])
    for window in windows["windows"]:
        expected = scratch[_parse(window["window_start"])]
        assert window["di_percent"] == pytest.approx(expected.di_percent, rel=1e-9)
        assert window["n_bins"] == expected.n_bins

    one_day = client.get(
        f"/v1/bridges/{bridge_id}/damage-index",
        params={"start": iso_z(T0 + 4 * DAY), "end": iso_z(T0 + 5 * DAY)},
    ).json()
    assert [w["window_start"] for w in one_day["windows"]] == [windows["windows"][4]["window_start"]]
    check_pages_with_a_cursor(client, bridge_id)
    check_daf_pattern_beside_the_baseline(client, bridge_id)


def _parse(text: str):  # type: ignore[no-untyped-def]
    from datetime import datetime

    return datetime.fromisoformat(text.replace("Z", "+00:00"))


def check_pages_with_a_cursor(client: TestClient, bridge_id: int) -> None:
    first = client.get(f"/v1/bridges/{bridge_id}/damage-index", params={"limit": 2}).json()
    assert len(first["windows"]) == 2 and first["next"]
    second = client.get(
        f"/v1/bridges/{bridge_id}/damage-index", params={"limit": 2, "cursor": first["next"]}
    ).json()
    third = client.get(
        f"/v1/bridges/{bridge_id}/damage-index", params={"limit": 2, "cursor": second["next"]}
    ).json()
    starts = [w["window_start"] for page in (first, second, third) for w in page["windows"]]
    assert len(starts) == 5 == len(set(starts)) and third["next"] is None


def test_baseline_retry_conflict_and_detail(client: TestClient, loaded: dict) -> None:
    bridge_id = loaded["id"]
    body = {"name": "h", "start": iso_z(T0), "end": iso_z(T0 + 3 * DAY)}
    created = client.post(f"/v1/bridges/{bridge_id}/baselines", json=body)
    again = client.post(f"/v1/bridges/{bridge_id}/baselines", json=body)
    assert (created.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == created.json()["id"]
    conflict = client.post(f"/v1/bridges/{bridge_id}/baselines", json={**body, "end": iso_z(T0 + 2 * DAY)})
    assert conflict.status_code == 409
    assert conflict.headers["content-type"].startswith("application/problem+json")

    detail = client.get(f"/v1/bridges/{bridge_id}/baselines/{created.json()['id']}").json()
    assert detail["active"] is False
    assert sum(b["count"] for b in detail["bins"]) == 120 * 15
    assert all(b["speed_low_m_s"] < b["speed_high_m_s"] for b in detail["bins"])
    listing = client.get(f"/v1/bridges/{bridge_id}/baselines").json()
    assert [b["id"] for b in listing["items"]] == [created.json()["id"]]

    activated = client.post(f"/v1/bridges/{bridge_id}/baselines/{created.json()['id']}/activate")
    assert activated.status_code == 200 and activated.json()["active"] is True
    assert client.get(f"/v1/bridges/{bridge_id}").json()["active_baseline_id"] == created.json()["id"]
    check_baseline_bad_requests(client, bridge_id)


def check_baseline_bad_requests(client: TestClient, bridge_id: int) -> None:
    cases = [
        ({"name": "x", "start": iso_z(T0 + DAY), "end": iso_z(T0)}, 422),
        ({"name": "x", "start": iso_z(T0 + 30 * DAY), "end": iso_z(T0 + 31 * DAY)}, 422),
        ({"name": "x", "start": iso_z(T0), "end": iso_z(T0 + DAY), "vehicle_class": "1+2"}, 422),
        ({"name": "x", "start": "2026-12-01T00:00:00", "end": iso_z(T0 + DAY)}, 422),
        ({"name": "x", "start": iso_z(T0), "end": iso_z(T0 + DAY), "colour": "red"}, 422),
    ]
    for body, status in cases:
        response = client.post(f"/v1/bridges/{bridge_id}/baselines", json=body)
        assert response.status_code == status, (body, response.text)
        assert response.json()["errors"], response.text
    assert client.post("/v1/bridges/999/baselines", json=cases[0][0]).status_code == 404
    assert client.get(f"/v1/bridges/{bridge_id}/baselines/999").status_code == 404


def check_daf_pattern_beside_the_baseline(client: TestClient, bridge_id: int) -> None:
    pattern = client.get(
        f"/v1/bridges/{bridge_id}/daf-pattern", params={"start": iso_z(T0), "end": iso_z(T0 + 3 * DAY)}
    ).json()
    assert pattern["vehicle_class"] == "1+1+3" and pattern["baseline"]["name"] == "healthy 2026-12"
    cells = pattern["cells"]
    assert sum(c["count"] for c in cells) == 120 * 15
    # Over the baseline's own period the pattern is the baseline.
    for cell in cells:
        assert cell["count"] == cell["baseline_count"]
        assert cell["mean_daf"] == pytest.approx(cell["baseline_mean_daf"], rel=1e-12)
    damaged = client.get(
        f"/v1/bridges/{bridge_id}/daf-pattern",
        params={"start": iso_z(T0 + 4 * DAY), "end": iso_z(T0 + 5 * DAY)},
    ).json()
    c_cells = [c for c in damaged["cells"] if c["group"] == "C" and c["count"] and c["baseline_count"]]
    assert np.mean([c["mean_daf"] - c["baseline_mean_daf"] for c in c_cells]) > 0
    bad = client.get(f"/v1/bridges/{bridge_id}/daf-pattern", params={"start": "yesterday"})
    assert bad.status_code == 422


def test_baseline_over_a_period_still_being_processed_is_409(client: TestClient, bridge: dict) -> None:
    bridge_id = bridge["id"]
    post_fleet(client, bridge_id, 20, T0, DAY, prefix="q", seed=9)
    body = {"name": "early", "start": iso_z(T0), "end": iso_z(T0 + DAY)}
    early = client.post(f"/v1/bridges/{bridge_id}/baselines", json=body)
    assert early.status_code == 409, early.text
    assert early.json()["unprocessed"] == 20 and early.headers["retry-after"]
    drain(client)
    assert client.post(f"/v1/bridges/{bridge_id}/baselines", json=body).status_code == 201


def test_times_outside_the_representable_range_are_422(client: TestClient, bridge: dict) -> None:
    bridge_id = bridge["id"]
    for params in (
        {"start": "0001-01-01T00:00:00+14:00"},
        {"end": "9999-12-31T23:59:59-14:00"},
        {"cursor": "0001-01-01T00:00:00+14:00"},
    ):
        for path in ("damage-index", "daf-pattern"):
            if "cursor" in params and path == "daf-pattern":
                continue
            response = client.get(f"/v1/bridges/{bridge_id}/{path}", params=params)
            assert response.status_code == 422, (path, params, response.text)
    response = client.post(
        f"/v1/bridges/{bridge_id}/baselines",
        json={"name": "x", "start": "0001-01-01T00:00:00+14:00", "end": iso_z(T0)},
    )
    assert response.status_code == 422, response.text
