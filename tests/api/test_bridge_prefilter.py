"""The pre-filter cut-off over HTTP: set at registration, changed by PATCH, checked at ingestion."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.api.problems import PROBLEM_JSON
from tests.api.helpers import at
from tests.synthetic import F1_HZ, bridge_body, passage_body


def _locs(response) -> list[tuple[str, ...]]:  # type: ignore[no-untyped-def]
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == PROBLEM_JSON
    return [tuple(e["loc"]) for e in response.json()["errors"]]


def test_registered_cutoff_is_stored_and_shown_and_none_is_the_default(client: TestClient) -> None:
    plain = client.post("/v1/bridges", json=bridge_body("plain")).json()
    assert plain["prefilter_cutoff_hz"] is None
    assert plain["reprocess_required"] is False
    created = client.post("/v1/bridges", json=bridge_body("filtered", prefilter_cutoff_hz=10.0))
    assert created.status_code == 201, created.text
    assert created.json()["prefilter_cutoff_hz"] == 10.0
    assert client.get(created.headers["location"]).json() == created.json()
    # A retry is the same registration only with the same cut-off.
    assert (
        client.post("/v1/bridges", json=bridge_body("filtered", prefilter_cutoff_hz=10.0)).status_code == 200
    )
    assert (
        client.post("/v1/bridges", json=bridge_body("filtered", prefilter_cutoff_hz=12.0)).status_code == 409
    )


@pytest.mark.parametrize("cutoff", [0, -1.0, 5e4 + 1, "ten", True, [10.0], F1_HZ, 1.0])
def test_bad_cutoffs_are_422_naming_the_field(client: TestClient, cutoff: object) -> None:
    response = client.post("/v1/bridges", json=bridge_body(prefilter_cutoff_hz=cutoff))
    assert ("body", "prefilter_cutoff_hz") in _locs(response)
    assert client.get("/v1/bridges").json()["items"] == []


def test_patch_changes_the_cutoff_and_says_when_a_reprocess_is_needed(client: TestClient) -> None:
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    url = f"/v1/bridges/{bridge['id']}"
    # No passages yet: nothing is stale.
    response = client.patch(url, json={"prefilter_cutoff_hz": 10.0})
    assert response.status_code == 200, response.text
    assert response.json()["prefilter_cutoff_hz"] == 10.0
    assert response.json()["reprocess_required"] is False
    posted = client.post(f"{url}/passages", json=passage_body("p-1", at(0), 16.0))
    assert posted.status_code == 202, posted.text
    # The same value again changes nothing; another one marks the stored DAFs stale.
    assert client.patch(url, json={"prefilter_cutoff_hz": 10.0}).json()["reprocess_required"] is False
    changed = client.patch(url, json={"prefilter_cutoff_hz": None})
    assert changed.status_code == 200
    assert changed.json()["prefilter_cutoff_hz"] is None
    assert changed.json()["reprocess_required"] is True
    assert changed.json()["prefilter_changed_at"] is not None
    assert client.get(url).json()["reprocess_required"] is True
    # An empty body is a no-op; other fields are not settable here.
    assert client.patch(url, json={}).json()["prefilter_cutoff_hz"] is None
    assert ("body", "f1_hz") in _locs(client.patch(url, json={"f1_hz": 4.0}))
    assert ("body", "prefilter_cutoff_hz") in _locs(client.patch(url, json={"prefilter_cutoff_hz": 2.0}))
    assert client.patch("/v1/bridges/999", json={"prefilter_cutoff_hz": 10.0}).status_code == 404


def test_a_cutoff_no_stored_passage_can_honour_is_refused(client: TestClient) -> None:
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    url = f"/v1/bridges/{bridge['id']}"
    slow = passage_body("slow", at(0), 16.0, sampling_rate_hz=200.0)
    assert client.post(f"{url}/passages", json=slow).status_code == 202
    response = client.patch(url, json={"prefilter_cutoff_hz": 100.0})
    assert _locs(response) == [("body", "prefilter_cutoff_hz")]
    assert "200 Hz" in response.json()["errors"][0]["msg"]
    assert client.get(url).json()["prefilter_cutoff_hz"] is None


def test_ingestion_refuses_a_passage_sampled_too_slowly_for_the_cutoff(client: TestClient) -> None:
    bridge = client.post("/v1/bridges", json=bridge_body(prefilter_cutoff_hz=100.0)).json()
    url = f"/v1/bridges/{bridge['id']}/passages"
    response = client.post(url, json=passage_body("slow", at(0), 16.0, sampling_rate_hz=200.0))
    assert _locs(response) == [("body", "sampling_rate_hz")]
    assert response.json()["errors"][0]["type"] == "below_prefilter_nyquist"
    assert client.post(url, json=passage_body("fast", at(1), 16.0, sampling_rate_hz=500.0)).status_code == 202
    batch = client.post(
        f"{url}/batch",
        json={"passages": [passage_body("slow-2", at(2), 16.0, sampling_rate_hz=200.0)]},
    )
    assert batch.status_code in (200, 207), batch.text
    assert "below_prefilter_nyquist" in batch.text


def test_a_bridge_estimating_its_f1_takes_a_cutoff(client: TestClient) -> None:
    body = bridge_body(prefilter_cutoff_hz=10.0)
    del body["f1_hz"]
    created = client.post("/v1/bridges", json=body)
    assert created.status_code == 201, created.text
    assert created.json()["prefilter_cutoff_hz"] == 10.0
