"""A bridge registered without f1_hz: held passages, the start-up estimate, then DAFs as with that f1.

Passages are the synthetic model's (tests/synthetic.py) ringing at the simulator's modal f1,
4.2401 Hz, with 2 % strain noise and a 2 s free-vibration tail; written with the factories
(ingestion's own shape) except one sent over HTTP, and processed by the real worker.
"""

from __future__ import annotations

import math
from datetime import datetime, timedelta

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from app.analysis.static_estimate import filter_span_samples
from app.db.models import Bridge
from app.services.bridges import F1_ESTIMATE_MIN_PASSAGES
from app.worker.loop import Worker
from app.worker.reprocess import reprocess_bridge
from tests.factories import T0, make_passage
from tests.synthetic import PAPER_TRUCK_AXLE_SPACINGS_M, bridge_body, crossing_duration_s, passage_body

MODAL_F1_HZ = 4.2401  # the simulator's healthy plate (README, "The simulator")
TAIL_S = 2.0
NOISE_MICROSTRAIN = 0.8  # 2 % of the ~40 microstrain midspan peak
N_PASSAGES = F1_ESTIMATE_MIN_PASSAGES + 6


def _factory(client: TestClient) -> sessionmaker[Session]:
    return client.app.state.session_factory  # type: ignore[attr-defined,no-any-return]


def _worker(client: TestClient, batch_size: int = 25) -> Worker:
    settings = client.app.state.settings.model_copy(update={"worker_batch_size": batch_size})  # type: ignore[attr-defined]
    return Worker(_factory(client), settings)


def _options(i: int, speed_m_s: float) -> dict[str, object]:
    n_samples = math.ceil((crossing_duration_s(speed_m_s, PAPER_TRUCK_AXLE_SPACINGS_M) + TAIL_S) * 1000) + 1
    return {
        "n_samples": n_samples,
        "f1_hz": MODAL_F1_HZ,
        "noise_microstrain": NOISE_MICROSTRAIN,
        "seed": i,
        "dynamic_phase_rad": 0.3 * (i % 7),
    }


def _speeds(n: int) -> list[float]:
    return [float(v) for v in np.random.default_rng(12).uniform(15.0, 18.0, size=n)]


def _store_fleet(client: TestClient, bridge_id: int, n: int, *, first: int = 0) -> list[int]:
    """Passages first..n-1 of the fleet (the same records for every bridge), queued."""
    ids = []
    with _factory(client)() as session, session.begin():
        bridge = session.get(Bridge, bridge_id)
        assert bridge is not None
        for i, speed in enumerate(_speeds(n)[first:], start=first):
            passage = make_passage(
                session, bridge, f"p-{i}", T0 + timedelta(minutes=i), speed, **_options(i, speed)
            )
            ids.append(passage.id)
    return ids


def _dafs(client: TestClient, passage_ids: list[int]) -> list[dict[str, float | None]]:
    out = []
    for pid in passage_ids:
        body = client.get(f"/v1/passages/{pid}").json()
        assert body["status"] == "processed", body
        out.append(body["daf"])
    return out


def test_a_bridge_without_f1_estimates_it_then_computes_the_dafs_of_a_bridge_registered_with_it(
    client: TestClient,
) -> None:
    without_f1 = {k: v for k, v in bridge_body("No f1").items() if k != "f1_hz"}
    response = client.post("/v1/bridges", json=without_f1)
    assert response.status_code == 201, response.text
    created = response.json()
    assert created["f1_hz"] is None and created["f1_source"] == "estimating" and created["f1_since"] is None
    assert created["f1_estimate"]["state"] == "estimating" and created["f1_estimate"]["count"] == 0
    bridge_id = created["id"]

    # One over HTTP: ingestion takes it although no filter span is known yet.
    speed = _speeds(1)[0]
    body = passage_body("p-0", T0, speed, temperature_c=None, lane=None, decimals=4, **_options(0, speed))
    sent = client.post(f"/v1/bridges/{bridge_id}/passages", json=body)
    assert sent.status_code == 202, sent.text
    ids = [sent.json()["id"], *_store_fleet(client, bridge_id, N_PASSAGES, first=1)]

    # Fewer than the required count processed: held, f1 measured, no DAF, a reason.
    worker = _worker(client, batch_size=20)
    assert worker.drain(max_batches=1) == 20
    held = client.get(f"/v1/passages/{ids[0]}").json()
    assert held["status"] == "awaiting_f1" and held["daf"] in (None, {})
    assert held["f1_hz"] == pytest.approx(MODAL_F1_HZ, rel=0.01)
    assert "estimating" in held["reason"]
    progress = client.get(f"/v1/bridges/{bridge_id}").json()
    assert progress["f1_source"] == "estimating" and progress["f1_hz"] is None
    assert progress["f1_estimate"]["passages_awaiting"] == 20
    assert progress["f1_estimate"]["count"] == 20
    assert progress["measured_f1"] is None and progress["f1_mismatch"] is None
    # A baseline over the period would miss the held passages: refused while they wait.
    refused = client.post(
        f"/v1/bridges/{bridge_id}/baselines",
        json={"name": "early", "start": "2026-11-30T00:00:00Z", "end": "2026-12-02T00:00:00Z"},
    )
    assert refused.status_code == 409, refused.text
    assert refused.headers["content-type"].startswith("application/problem+json")
    # The dashboard pages of a bridge without an f1 and of a held passage render.
    bridge_page = client.get(f"/bridges/{bridge_id}")
    assert bridge_page.status_code == 200 and "estimating: its passages wait" in bridge_page.text
    page = client.get(f"/passages/{ids[0]}")
    assert page.status_code == 200 and "awaiting_f1" in page.text

    before = datetime.fromisoformat(created["created_at"])
    worker.drain()
    estimated = client.get(f"/v1/bridges/{bridge_id}").json()
    assert estimated["f1_source"] == "estimated"
    assert estimated["f1_hz"] == pytest.approx(MODAL_F1_HZ, rel=0.002)
    assert datetime.fromisoformat(estimated["f1_since"]) >= before
    estimate = estimated["f1_estimate"]
    assert estimate["state"] == "stable" and estimate["passages_awaiting"] == 0
    assert F1_ESTIMATE_MIN_PASSAGES <= estimate["count"] <= N_PASSAGES
    assert estimate["standard_error_hz"] <= estimate["max_relative_standard_error"] * estimated["f1_hz"]
    assert "(estimated since " in client.get(f"/bridges/{bridge_id}").text
    listed = {b["id"]: b for b in client.get("/v1/bridges").json()["items"]}
    assert listed[bridge_id]["f1_source"] == "estimated"
    assert listed[bridge_id]["f1_since"] == estimated["f1_since"]

    # Every passage, held or not, was processed in full with the estimate: none lost.
    statuses = client.get(f"/v1/bridges/{bridge_id}/passages", params={"limit": 200}).json()["items"]
    assert len(statuses) == N_PASSAGES and {p["status"] for p in statuses} == {"processed"}
    estimated_dafs = _dafs(client, ids)

    # The same records on a bridge registered with that f1: the same DAFs, to the bit.
    twin = client.post("/v1/bridges", json=bridge_body("Twin", f1_hz=estimated["f1_hz"])).json()
    assert twin["f1_source"] == "registered" and twin["f1_since"] == twin["created_at"]
    assert twin["f1_estimate"] is None
    twin_first = client.post(f"/v1/bridges/{twin['id']}/passages", json=body).json()["id"]
    twin_ids = [twin_first, *_store_fleet(client, twin["id"], N_PASSAGES, first=1)]
    _worker(client).drain()
    assert _dafs(client, twin_ids) == estimated_dafs
    # And the span is the modal f1's: the estimate is close enough not to move it.
    assert filter_span_samples(1000.0, estimated["f1_hz"]) == filter_span_samples(1000.0, MODAL_F1_HZ)

    # Registering the same bridge again (f1 omitted, or null) is a retry, not a conflict.
    assert client.post("/v1/bridges", json=without_f1).status_code == 200
    again = client.post("/v1/bridges", json=bridge_body("No f1", f1_hz=None))
    assert again.status_code == 200 and again.json()["id"] == bridge_id
    other = client.post("/v1/bridges", json=bridge_body("No f1", f1_hz=MODAL_F1_HZ))
    assert other.status_code == 409


def test_a_bridge_whose_tails_hold_no_f1_keeps_its_passages_until_an_f1_is_given(
    client: TestClient,
) -> None:
    bridge_id = client.post("/v1/bridges", json=bridge_body("Short records", f1_hz=None)).json()["id"]
    with _factory(client)() as session, session.begin():
        bridge = session.get(Bridge, bridge_id)
        assert bridge is not None
        # Records that end as the last axle leaves: no tail, so no f1, ever.
        ids = [
            make_passage(session, bridge, f"s-{i}", T0 + timedelta(minutes=i), 16.0, seed=i).id
            for i in range(5)
        ]
    _worker(client).drain()
    bridge = client.get(f"/v1/bridges/{bridge_id}").json()
    assert bridge["f1_source"] == "estimating"
    assert bridge["f1_estimate"]["passages_awaiting"] == 5 and bridge["f1_estimate"]["count"] == 0
    passage = client.get(f"/v1/passages/{ids[0]}").json()
    assert passage["status"] == "awaiting_f1" and passage["f1_reason"].startswith("tail too short")

    # The operator's way out: give the f1; the held passages are processed with it.
    report = reprocess_bridge(
        _factory(client),
        client.app.state.settings,
        bridge_id,
        f1_hz=4.24,
        progress=False,  # type: ignore[attr-defined]
    )
    assert report.processed == 5
    bridge = client.get(f"/v1/bridges/{bridge_id}").json()
    assert bridge["f1_source"] == "registered" and bridge["f1_hz"] == 4.24 and bridge["f1_since"] is not None
    assert client.get(f"/v1/passages/{ids[0]}").json()["status"] == "processed"


@pytest.mark.parametrize(
    ("f1_hz", "error_type"),
    [(0, "greater_than_equal"), (1e4, "less_than_equal"), ("4.2 Hz", "float_type"), (float("nan"), None)],
)
def test_a_bad_f1_is_still_a_problem_document(
    client: TestClient, f1_hz: object, error_type: str | None
) -> None:
    if isinstance(f1_hz, float) and math.isnan(f1_hz):
        response = client.post(
            "/v1/bridges",
            content=b'{"name": "x", "span_m": 20, "width_m": 9, "f1_hz": NaN, "sensors": []}',
            headers={"content-type": "application/json"},
        )
    else:
        response = client.post("/v1/bridges", json=bridge_body("Bad f1", f1_hz=f1_hz))
    assert response.status_code in (400, 422), response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    if error_type is not None:
        assert any(e["loc"][-1] == "f1_hz" and e["type"] == error_type for e in response.json()["errors"])
    assert client.get("/v1/bridges").json()["items"] == []
