"""Alert rules, events, webhook endpoints, metrics and CSV over HTTP (SQLite and PostgreSQL)."""

from __future__ import annotations

import csv
import io
import socket

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.main import create_app
from tests.synthetic import bridge_body


@pytest.fixture
def make(database_url: str):  # type: ignore[no-untyped-def]
    clients = []

    def build(**overrides: object) -> TestClient:
        client = TestClient(
            create_app(Settings(database_url=database_url, **overrides)), raise_server_exceptions=False
        )  # type: ignore[arg-type]
        client.__enter__()
        clients.append(client)
        return client

    yield build
    for client in clients:
        client.__exit__(None, None, None)


def _bridge(client: TestClient) -> int:
    response = client.post("/v1/bridges", json=bridge_body())
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _problem(response, status: int, field: str | None = None) -> dict:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    body = response.json()
    if field is not None:
        assert [e["loc"][-1] for e in body["errors"]] == [field], body
    return body


@pytest.mark.parametrize(
    "url",
    [
        "http://169.254.169.254/latest/meta-data",
        "http://10.0.0.1/hook",
        "http://localhost:9/hook",
        "http://127.0.0.1:9/hook",
        "http://[::1]:9/hook",
        "http://[::ffff:10.0.0.1]/hook",
        "ftp://example.org/hook",
        "http://user:pw@127.0.0.1/hook",
    ],
)
def test_ssrf_targets_are_refused_with_a_problem(make, url: str) -> None:
    client = make()
    bridge_id = _bridge(client)
    response = client.post(f"/v1/bridges/{bridge_id}/webhook-endpoints", json={"url": url})
    body = _problem(response, 422, "url")
    assert "refused" in body["detail"]


def test_localhost_resolves_to_loopback_here() -> None:
    assert any(info[4][0] in ("127.0.0.1", "::1") for info in socket.getaddrinfo("localhost", 80))


def test_loopback_allowed_by_setting_but_link_local_never(make) -> None:
    client = make(webhook_allow_loopback=True)
    bridge_id = _bridge(client)
    ok = client.post(f"/v1/bridges/{bridge_id}/webhook-endpoints", json={"url": "http://localhost:9/hook"})
    assert ok.status_code == 201, ok.text
    assert ok.json()["secret"].startswith("whsec_")
    shown = client.get(ok.headers["Location"]).json()
    assert "secret" not in shown  # shown once
    _problem(
        client.post(f"/v1/bridges/{bridge_id}/webhook-endpoints", json={"url": "http://169.254.169.254/"}),
        422,
        "url",
    )
    endpoint_id = ok.json()["id"]
    patched = client.patch(ok.headers["Location"], json={"description": "pager", "enabled": False})
    assert patched.status_code == 200 and patched.json()["enabled"] is False
    rotated = client.post(f"{ok.headers['Location']}/rotate-secret")
    assert rotated.status_code == 200 and rotated.json()["secret"] != ok.json()["secret"]
    assert rotated.json()["previous_secret_expires_at"] is not None
    assert client.post(f"{ok.headers['Location']}/test").status_code == 409  # disabled
    client.patch(ok.headers["Location"], json={"enabled": True})
    test = client.post(f"{ok.headers['Location']}/test")
    assert test.status_code == 202 and test.json()["message_id"].startswith("msg_")
    listed = client.get(f"/v1/bridges/{bridge_id}/webhook-endpoints").json()
    assert [e["id"] for e in listed["items"]] == [endpoint_id]
    attempts = client.get(f"{ok.headers['Location']}/attempts")
    assert attempts.status_code == 200 and attempts.json()["items"] == []  # nobody delivers here
    assert client.delete(ok.headers["Location"]).status_code == 204
    assert client.get(ok.headers["Location"]).status_code == 404


def test_damage_score_rules_are_accepted_and_auto_is_for_the_score_only(make) -> None:
    client = make()
    bridge_id = _bridge(client)
    url = f"/v1/bridges/{bridge_id}/alert-rules"
    auto = client.post(url, json={"name": "auto"})
    assert auto.status_code == 201, auto.text
    assert auto.json()["indicator"] == "damage_score" and auto.json()["threshold"] == "auto"
    fixed = client.post(url, json={"name": "s", "indicator": "damage_score", "threshold": 3.0})
    assert fixed.status_code == 201, fixed.text
    _problem(
        client.post(url, json={"name": "a", "indicator": "di_percent", "threshold": "auto"}), 422, "threshold"
    )


def test_rule_crud_and_validation(make) -> None:
    client = make(webhook_allow_loopback=True)
    bridge_id = _bridge(client)
    endpoint = client.post(
        f"/v1/bridges/{bridge_id}/webhook-endpoints", json={"url": "http://127.0.0.1:9/"}
    ).json()
    url = f"/v1/bridges/{bridge_id}/alert-rules"
    rule = {
        "name": "DI",
        "indicator": "di_percent",
        "threshold": 5.0,
        "clear_threshold": 3.0,
        "for_windows": 2,
        "min_coverage": 0.5,
        "min_passages": 10,
        "endpoint_ids": [endpoint["id"]],
    }
    created = client.post(url, json=rule)
    assert created.status_code == 201, created.text
    read = created.json()
    assert read["state"] == "normal" and read["threshold"] == 5.0 and read["endpoint_ids"] == [endpoint["id"]]
    assert client.post(url, json=rule).status_code == 409
    _problem(client.post(url, json={**rule, "name": "x", "clear_threshold": 6.0}), 422, "clear_threshold")
    _problem(client.post(url, json={**rule, "name": "x", "endpoint_ids": [999]}), 422, "endpoint_ids")
    _problem(
        client.post(url, json={**rule, "name": "x", "indicator": "group_di_percent"}), 422, "sensor_group"
    )
    _problem(client.post(url, json={**rule, "name": "x", "for_windows": 0}), 422)
    _problem(client.post(url, json={**rule, "name": "x", "threshold": "5"}), 422)
    group = client.post(url, json={**rule, "name": "C", "indicator": "group_di_percent", "sensor_group": "C"})
    assert group.status_code == 201, group.text
    patched = client.patch(created.headers["Location"], json={"for_windows": 3, "clear_threshold": None})
    assert patched.status_code == 200 and patched.json()["for_windows"] == 3
    assert patched.json()["clear_threshold"] is None
    _problem(client.patch(created.headers["Location"], json={"threshold": None}), 422, "threshold")
    page = client.get(url, params={"limit": 1}).json()
    assert len(page["items"]) == 1 and page["next"]
    assert client.get(url, params={"cursor": page["next"]}).json()["items"][0]["name"] == "C"
    endpoint_url = f"/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint['id']}"
    assert client.delete(endpoint_url).status_code == 204
    assert client.get(group.headers["Location"]).json()["endpoint_ids"] == []  # rules stop naming it
    assert client.delete(created.headers["Location"]).status_code == 204
    assert client.get(created.headers["Location"]).status_code == 404
    assert client.get("/v1/bridges/999/alert-rules").status_code == 404


def test_alerts_list_filters_csv_and_metrics_respond(make) -> None:
    client = make()
    bridge_id = _bridge(client)
    alerts = client.get(f"/v1/bridges/{bridge_id}/alerts", params={"state": "firing"})
    assert alerts.status_code == 200 and alerts.json() == {"items": [], "next": None}
    _problem(client.get(f"/v1/bridges/{bridge_id}/alerts", params={"state": "burning"}), 422)
    as_csv = client.get(f"/v1/bridges/{bridge_id}/alerts", headers={"Accept": "text/csv"})
    assert as_csv.headers["content-type"].startswith("text/csv")
    assert next(csv.reader(io.StringIO(as_csv.text)))[:3] == ["id", "rule_id", "occurred_at"]
    di_csv = client.get(f"/v1/bridges/{bridge_id}/damage-index", params={"format": "csv"})
    assert di_csv.status_code == 200 and di_csv.text.startswith("window_start,window_end,di_percent")
    assert client.get(f"/v1/bridges/{bridge_id}/damage-index").json()["windows"] == []  # JSON still
    passages = client.get(f"/v1/bridges/{bridge_id}/passages.csv")
    header = next(csv.reader(io.StringIO(passages.text)))
    assert header[0] == "passage_id" and "daf_A1" in header
    _problem(client.post(f"/v1/bridges/{bridge_id}/alerts/1/acknowledge", json={"by": "ops"}), 404)
    metrics = client.get("/metrics")
    assert metrics.status_code == 200 and metrics.headers["content-type"].startswith("text/plain")
    assert "shm_queue_depth 0.0" in metrics.text
    assert "shm_processing_latency_seconds_bucket" in metrics.text


def test_every_metric_the_ops_examples_use_is_exposed(make) -> None:
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "ops"
    text = (root / "prometheus-alerts.yml").read_text() + (root / "grafana-dashboard.json").read_text()
    used = set(re.findall(r"\bshm_[a-z0-9_]+", text)) - {"shm_service"}
    exposed = make().get("/metrics").text
    types = set(re.findall(r"^# TYPE (\S+) ", exposed, re.MULTILINE))
    missing = sorted(name for name in used if name not in types and name.removesuffix("_bucket") not in types)
    assert missing == []
