"""f1 over HTTP: per passage, per window (JSON and CSV), and the bridge's registered-vs-measured check."""

from __future__ import annotations

import csv
import io
import math
from datetime import timedelta

import numpy as np
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from app.services.bridges import F1_MEASURED_MIN_PASSAGES
from app.worker.loop import Worker
from tests.factories import T0
from tests.synthetic import F1_HZ, PAPER_TRUCK_AXLE_SPACINGS_M, bridge_body, crossing_duration_s, passage_body

TAIL_SAMPLES = 2000  # 2 s at 1 kHz


def post_passages_with_tails(client: TestClient, bridge_id: int, n: int, *, seed: int) -> list[int]:
    ids = []
    for i, speed in enumerate(np.random.default_rng(seed).uniform(15.0, 18.0, size=n)):
        n_samples = math.ceil(crossing_duration_s(float(speed), PAPER_TRUCK_AXLE_SPACINGS_M) * 1000) + 1
        body = passage_body(
            f"t-{seed}-{i}",
            T0 + timedelta(hours=i),
            float(speed),
            n_samples=n_samples + TAIL_SAMPLES,
            noise_microstrain=0.5,
            seed=i,
            temperature_c=10.0 + i,
            decimals=4,
        )
        response = client.post(f"/v1/bridges/{bridge_id}/passages", json=body)
        assert response.status_code == 202, response.text
        ids.append(response.json()["id"])
    return ids


def drain(client: TestClient) -> int:
    return Worker(client.app.state.session_factory, client.app.state.settings).drain()  # type: ignore[attr-defined]


def test_f1_per_passage_per_window_and_the_mismatch_warning(client: TestClient) -> None:
    n = F1_MEASURED_MIN_PASSAGES + 2
    right = client.post("/v1/bridges", json=bridge_body("Right f1")).json()
    # Registered 6 % high: the measured f1 (the tails ring at 4.24 Hz) must say so.
    wrong = client.post("/v1/bridges", json=bridge_body("Wrong f1", f1_hz=round(1.06 * F1_HZ, 4))).json()
    right_ids = post_passages_with_tails(client, right["id"], n, seed=1)
    post_passages_with_tails(client, wrong["id"], n, seed=2)
    assert client.get(f"/v1/bridges/{right['id']}").json()["measured_f1"] is None  # none processed yet
    assert drain(client) == 2 * n

    passage = client.get(f"/v1/passages/{right_ids[0]}").json()
    assert passage["f1_hz"] == pytest.approx(F1_HZ, rel=0.003)
    assert 0 < passage["f1_standard_error_hz"] < 0.003 * F1_HZ
    assert passage["f1_quality_db"] > 25 and passage["f1_reason"] is None

    page = client.get(f"/v1/bridges/{right['id']}/damage-index").json()
    (window,) = page["windows"]
    assert window["f1_count"] == n
    assert window["f1_hz"] == pytest.approx(F1_HZ, rel=0.002)
    assert 0 < window["f1_standard_error_hz"] < 0.001 * F1_HZ
    assert window["mean_temperature_c"] == pytest.approx(10.0 + (n - 1) / 2)

    response = client.get(f"/v1/bridges/{right['id']}/damage-index", params={"format": "csv"})
    (row,) = list(csv.DictReader(io.StringIO(response.text)))
    assert float(row["f1_hz"]) == pytest.approx(window["f1_hz"], rel=1e-9)
    assert int(row["f1_count"]) == n
    assert float(row["mean_temperature_c"]) == pytest.approx(window["mean_temperature_c"])

    good = client.get(f"/v1/bridges/{right['id']}").json()
    assert good["measured_f1"]["f1_hz"] == pytest.approx(F1_HZ, rel=0.002)
    assert good["measured_f1"]["n_passages"] == n
    assert abs(good["measured_f1"]["difference_percent"]) < 0.2
    assert good["f1_mismatch"] is None

    bad = client.get(f"/v1/bridges/{wrong['id']}").json()
    assert bad["measured_f1"]["difference_percent"] == pytest.approx(100 * (1 / 1.06 - 1), abs=0.3)
    assert bad["f1_mismatch"] is not None and "differs from the measured" in bad["f1_mismatch"]
    listed = {b["id"]: b for b in client.get("/v1/bridges").json()["items"]}
    assert listed[wrong["id"]]["f1_mismatch"] == bad["f1_mismatch"]
    assert listed[right["id"]]["f1_mismatch"] is None

    # The same comparison in /metrics, computed from the database at the scrape.
    samples = {
        (s.name, s.labels.get("bridge_id")): s
        for family in text_string_to_metric_families(client.get("/metrics").text)
        for s in family.samples
    }
    for body, bridge in ((good, right), (bad, wrong)):
        key = str(bridge["id"])
        expected_ratio = body["measured_f1"]["difference_percent"] / 100
        assert samples[("shm_f1_mismatch_ratio", key)].value == pytest.approx(expected_ratio, rel=1e-9)
        assert samples[("shm_f1_measured_hz", key)].value == pytest.approx(body["measured_f1"]["f1_hz"])
        assert samples[("shm_f1_hz", key)].labels["source"] == "registered"
        assert samples[("shm_f1_estimating", key)].value == 0
    assert samples[("shm_f1_mismatch", str(right["id"]))].value == 0
    assert samples[("shm_f1_mismatch", str(wrong["id"]))].value == 1
    # Independent of the service: 6 % high registered, so measured / registered - 1 = 1/1.06 - 1.
    assert samples[("shm_f1_mismatch_ratio", str(wrong["id"]))].value == pytest.approx(
        1 / 1.06 - 1, abs=0.003
    )


def test_metrics_before_any_passage_and_for_a_bridge_estimating_its_f1(client: TestClient) -> None:
    registered = client.post("/v1/bridges", json=bridge_body("Registered")).json()
    estimating = client.post("/v1/bridges", json=bridge_body("Estimating", f1_hz=None)).json()
    text = client.get("/metrics").text
    samples = {
        (s.name, s.labels.get("bridge_id")): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }
    assert samples[("shm_f1_estimating", str(estimating["id"]))] == 1
    assert samples[("shm_f1_estimating", str(registered["id"]))] == 0
    assert samples[("shm_f1_hz", str(registered["id"]))] == F1_HZ
    assert ("shm_f1_hz", str(estimating["id"])) not in samples
    # Too few passages with an f1: no ratio rather than a misleading 0.
    assert not any(name == "shm_f1_mismatch_ratio" for name, _ in samples)
