"""The damage score and its calibration over HTTP."""

from __future__ import annotations

import csv
import io
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient

from app.analysis.damage_score import false_alarm_probability, score_threshold
from app.api.schemas.damage import DamageIndexPage
from tests.factories import T0
from tests.synthetic import iso_z

DAY = timedelta(days=1)


def test_baseline_shows_its_calibration_and_windows_their_score(client: TestClient, loaded: dict) -> None:
    bridge_id = loaded["id"]
    before = client.get(f"/v1/bridges/{bridge_id}/damage-index").json()
    assert before["damage_score_threshold"] is None
    assert all(w["damage_score"] is None and w["di_noise_floor_percent"] is None for w in before["windows"])
    created = client.post(
        f"/v1/bridges/{bridge_id}/baselines",
        json={"name": "h", "start": iso_z(T0), "end": iso_z(T0 + 3 * DAY), "activate": True},
    )
    assert created.status_code == 201, created.text
    expected_p = false_alarm_probability(86_400.0, 1.0)
    calibration = client.get(created.headers["location"]).json()["calibration"]
    assert calibration["calibrated"] is True
    assert calibration["n_pseudo_windows"] == 2000 and calibration["passages_per_window"] == 40
    assert calibration["false_alarms_per_year"] == 1.0
    assert calibration["false_alarm_probability_per_window"] == pytest.approx(expected_p)
    assert (
        calibration["threshold"]
        == pytest.approx(score_threshold(expected_p))
        == pytest.approx(2.778, abs=1e-3)
    )
    assert 0.5 < calibration["mean_z2"] < 2 and calibration["dispersion"] > 0
    assert calibration["third_cumulant"] is not None
    assert calibration["tail_guard"] >= 1.0
    assert calibration["temperature_bin_width_c"] is None  # velocity cells, pooled sd
    assert created.json()["calibration"] == calibration

    page = client.get(f"/v1/bridges/{bridge_id}/damage-index").json()
    threshold = calibration["threshold"]
    assert page["damage_score_threshold"] == threshold
    windows = page["windows"]
    assert [w["damage_score_threshold"] for w in windows] == [threshold] * 5
    healthy, damaged = windows[3], windows[4]
    assert healthy["damage_score"] < threshold < damaged["damage_score"]
    assert damaged["damage_score_p_value"] < expected_p < healthy["damage_score_p_value"]
    assert set(damaged["damage_score_by_group"]) == {"A", "B", "C"}
    assert damaged["damage_score_by_group"]["C"] > threshold
    assert all(0 < w["di_noise_floor_percent"] < 100 for w in windows)

    text = client.get(f"/v1/bridges/{bridge_id}/damage-index", params={"format": "csv"}).text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert float(rows[4]["damage_score"]) == pytest.approx(damaged["damage_score"])
    assert float(rows[4]["di_noise_floor_percent"]) == pytest.approx(damaged["di_noise_floor_percent"])
    assert float(rows[4]["damage_score_threshold"]) == pytest.approx(threshold)


def test_damage_index_json_is_exactly_the_schemas_encoding(client: TestClient, loaded: dict) -> None:
    # The route encodes the service's views directly instead of through the response model:
    # the document must be what the schema itself would give, field for field, format for format.
    bridge_id = loaded["id"]
    client.post(
        f"/v1/bridges/{bridge_id}/baselines",
        json={"name": "h", "start": iso_z(T0), "end": iso_z(T0 + 3 * DAY), "activate": True},
    ).raise_for_status()
    for params in ({}, {"limit": 2}):
        document = client.get(f"/v1/bridges/{bridge_id}/damage-index", params=params).json()
        assert document["windows"] and document["windows"][-1]["damage_score_by_group"]
        reencoded = DamageIndexPage.model_validate(document).model_dump(mode="json")
        assert reencoded == document
        assert document["windows"][0]["window_start"].endswith("Z")
