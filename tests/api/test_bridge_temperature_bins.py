"""The damage score's temperature bins over HTTP: a registration setting, shown, validated."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.api.problems import PROBLEM_JSON
from tests.synthetic import bridge_body


def test_the_width_is_stored_and_shown_and_none_is_the_default(client: TestClient) -> None:
    assert client.post("/v1/bridges", json=bridge_body("plain")).json()["temperature_bin_width_c"] is None
    created = client.post("/v1/bridges", json=bridge_body("binned", temperature_bin_width_c=2.0))
    assert created.status_code == 201, created.text
    assert created.json()["temperature_bin_width_c"] == 2.0
    assert client.get(created.headers["location"]).json() == created.json()
    # A retry is the same registration only with the same width.
    again = client.post("/v1/bridges", json=bridge_body("binned", temperature_bin_width_c=2.0))
    assert again.status_code == 200
    other = client.post("/v1/bridges", json=bridge_body("binned", temperature_bin_width_c=4.0))
    assert other.status_code == 409


@pytest.mark.parametrize("width", [0, -2.0, 0.4, 20.5, "two", True, [2.0]])
def test_bad_widths_are_422_naming_the_field(client: TestClient, width: object) -> None:
    response = client.post("/v1/bridges", json=bridge_body(temperature_bin_width_c=width))
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == PROBLEM_JSON
    assert ("body", "temperature_bin_width_c") in [tuple(e["loc"]) for e in response.json()["errors"]]
    assert client.get("/v1/bridges").json()["items"] == []
