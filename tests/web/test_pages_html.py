"""The dashboard at the HTTP level: what reads with JavaScript off, and nothing from elsewhere."""

from __future__ import annotations

import json
import re

import pytest
from fastapi.testclient import TestClient

EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["'](?:https?:)?//""", re.IGNORECASE)


def assets_of(html: str) -> list[str]:
    return re.findall(r"""(?:src|href)="(/static/[^"]+)\"""", html)


def figure(html: str, element_id: str) -> dict:
    match = re.search(rf'<script type="application/json" id="{element_id}">(.*?)</script>', html, re.S)
    assert match, f"no {element_id} in the page"
    return json.loads(match.group(1))


def check_page(client: TestClient, url: str) -> str:
    response = client.get(url)
    assert response.status_code == 200, response.text[:500]
    assert response.headers["content-type"].startswith("text/html")
    html = response.text
    assert not EXTERNAL.search(html), "the page loads something from another host"
    for asset in assets_of(html):
        assert client.get(asset).status_code == 200, asset
    return html


def test_empty_dashboard_says_what_to_do(web_client: TestClient) -> None:
    html = check_page(web_client, "/")
    assert "No bridge is registered yet" in html


def text_of(cell_html: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", "", cell_html)).strip()


def bridge_row(html: str, bridge_id: int) -> list[str]:
    row = re.search(rf'<tr data-bridge-id="{bridge_id}">(.*?)</tr>', html, re.S)
    assert row, html
    return [text_of(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row.group(1), re.S)]


def table_rows(html: str, table_id: str) -> dict[str, list[str]]:
    """``{data-*-id: [cell texts]}`` of a server-rendered table."""
    table = re.search(rf'<table class="data" id="{table_id}">(.*?)</table>', html, re.S)
    assert table, f"no table {table_id}"
    rows = re.findall(r'<tr data-[a-z]+-id="(\d+)">(.*?)</tr>', table.group(1), re.S)
    return {i: [text_of(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)] for i, row in rows}


def test_bridges_list_shows_latest_di_and_counts(web_client: TestClient, story: dict) -> None:
    html = check_page(web_client, "/")
    page = web_client.get(f"/v1/bridges/{story['id']}/damage-index").json()
    latest = page["windows"][-1]
    cells = bridge_row(html, story["id"])
    assert cells[0] == "Dashboard bridge"
    assert cells[2] == f"{latest['di_percent']:.2f} %"
    assert cells[4] == f"{latest['damage_score']:.2f}"
    # Without a score rule, the score's threshold is the calibrated one the API shows.
    assert cells[5] == f"{page['damage_score_threshold']:.2f}"
    # No rule: the DI threshold and alert columns say so, with no invented number.
    assert (cells[6], cells[7]) == ("no DI rule", "no rules")
    assert cells[10] == "0" and cells[11] == "0"  # backlog, rejected: the worker drained all


def test_bridges_list_shows_the_most_urgent_alert_state(web_client: TestClient, alert_story: dict) -> None:
    cells = bridge_row(check_page(web_client, "/"), alert_story["id"])
    rules = web_client.get(f"/v1/bridges/{alert_story['id']}/alert-rules").json()["items"]
    # error (the rejections rule) outranks firing (score, group B) and resolved (DI).
    assert sorted(r["state"] for r in rules) == ["error", "firing", "firing", "resolved"]
    assert cells[7] == "error"
    # The lowest DI trigger among the enabled di_percent rules (70 % and 150 %).
    assert cells[6] == "70.00 %"


def test_bridge_page_alerts_without_javascript(web_client: TestClient, alert_story: dict) -> None:
    bridge_id = alert_story["id"]
    html = check_page(web_client, f"/bridges/{bridge_id}")
    assert "<script" not in html.split('<section id="alerts">')[1].split("</section>")[0]
    rules = web_client.get(f"/v1/bridges/{bridge_id}/alert-rules").json()["items"]
    threshold = web_client.get(f"/v1/bridges/{bridge_id}/damage-index").json()["damage_score_threshold"]
    shown_rules = table_rows(html, "alert-rules")
    assert len(shown_rules) == len(rules) == 4
    for rule in rules:
        name, indicator, trigger, clear, for_windows, state, since = shown_rules[str(rule["id"])]
        assert name == rule["name"]
        assert indicator == f"{rule['indicator']} {rule['sensor_group'] or ''}".strip()
        assert trigger == (
            f"auto ({threshold:.2f})" if rule["threshold"] == "auto" else f"{rule['threshold']:.2f}"
        )
        assert clear == "= trigger" and for_windows == str(rule["for_windows"])
        assert state == rule["state"]
        assert since == rule["state_since"].replace("T", " ").replace("Z", "")[:19] + " UTC"
    names = {r["id"]: r["name"] for r in rules}
    events = web_client.get(f"/v1/bridges/{bridge_id}/alerts?limit=1000").json()["items"]
    shown_events = table_rows(html, "alert-events")
    assert len(shown_events) == len(events) == 10
    for event in events:
        when, rule, state, value, limit, window, acknowledged = shown_events[str(event["id"])]
        assert when == event["occurred_at"].replace("T", " ").replace("Z", " UTC")[:19] + " UTC"
        assert rule == names[event["rule_id"]]
        assert state == f"{event['from_state']} → {event['to_state']}"
        assert value == f"{event['value']:.2f}" and limit == f"{event['threshold']:.2f}"
        assert window == event["window_start"].replace("T", " ").replace("Z", " UTC")
        assert acknowledged == "not acknowledged"
    # Acknowledged: the table names who did it.
    first = events[0]["id"]
    response = web_client.post(
        f"/v1/bridges/{bridge_id}/alerts/{first}/acknowledge", json={"by": "J. Murphy"}
    )
    assert response.status_code == 200, response.text
    again = table_rows(check_page(web_client, f"/bridges/{bridge_id}"), "alert-events")
    assert again[str(first)][6].startswith("J. Murphy (")
    assert '<dd id="alert-state"><span class="alert-error">error</span>' in html


def test_trend_figure_carries_the_alert_markers(web_client: TestClient, alert_story: dict) -> None:
    bridge_id = alert_story["id"]
    trend = figure(check_page(web_client, f"/bridges/{bridge_id}?range=all"), "trend-figure")
    events = web_client.get(f"/v1/bridges/{bridge_id}/alerts?limit=1000").json()["items"]
    expected = {e["id"]: e for e in events if e["to_state"] in ("firing", "resolved", "no_data", "error")}
    plotted = {}
    for trace in trend["data"]:
        if trace["name"].startswith("alert: "):
            for (event_id, rule, from_state, threshold, _), x, y in zip(
                trace["customdata"], trace["x"], trace["y"], strict=True
            ):
                plotted[event_id] = (trace["name"][7:], trace["yaxis"], x, y, (rule, from_state, threshold))
    assert set(plotted) == set(expected) and len(plotted) == 10
    names = {
        r["id"]: r["name"] for r in web_client.get(f"/v1/bridges/{bridge_id}/alert-rules").json()["items"]
    }
    for event_id, (state, axis, _, y, hover) in plotted.items():
        event = expected[event_id]
        assert state == event["to_state"]
        assert axis == ("y3" if event["indicator"] == "damage_score" else "y")
        assert y == pytest.approx(event["value"])
        assert hover == (names[event["rule_id"]], event["from_state"], pytest.approx(event["threshold"]))
    score = next(t for t in trend["data"] if t["name"] == "damage score")
    api = web_client.get(f"/v1/bridges/{bridge_id}/damage-index").json()["windows"]
    assert score["y"] == pytest.approx([w["damage_score"] for w in api], nan_ok=True)
    lines = {shape["name"]: shape for shape in trend["layout"]["shapes"]}
    assert lines["DI threshold"]["y0"] == 70.0
    assert lines["score threshold"]["yref"] == "y3"


def test_bridge_page_essentials_without_javascript(web_client: TestClient, story: dict) -> None:
    bridge_id = story["id"]
    html = check_page(web_client, f"/bridges/{bridge_id}")
    api = web_client.get(f"/v1/bridges/{bridge_id}/damage-index").json()["windows"]
    # The windows table lists the newest windows with their DI as the API gives it.
    table = re.search(r'<table class="data" id="windows">(.*?)</table>', html, re.S).group(1)
    for w in api[-3:]:
        assert f"{w['di_percent']:.2f} %" in table
    assert "healthy days" in html  # the baseline listed
    assert "no enabled alert rule" in html and "No alert rule on this bridge" in html
    assert "No alert event yet." in html
    # The trend figure's points are the API's windows, overall and per group.
    trend = figure(html, "trend-figure")
    overall = trend["data"][0]
    assert overall["y"] == pytest.approx([w["di_percent"] for w in api], nan_ok=True)
    group_b = next(t for t in trend["data"] if t["name"] == "DI, group B")
    assert group_b["y"] == pytest.approx([w["di_by_group_percent"].get("B") for w in api], nan_ok=True)
    coverage = next(t for t in trend["data"] if t["name"] == "coverage")
    assert coverage["y"] == pytest.approx([100 * w["coverage"] for w in api])
    assert "UTC" in trend["layout"]["xaxis"]["title"]["text"]
    assert "(%)" in trend["layout"]["yaxis"]["title"]["text"]


def test_time_range_narrows_the_trend(web_client: TestClient, story: dict) -> None:
    bridge_id = story["id"]
    everything = figure(check_page(web_client, f"/bridges/{bridge_id}?range=all"), "trend-figure")
    last_day = figure(check_page(web_client, f"/bridges/{bridge_id}?range=1d"), "trend-figure")
    assert len(everything["data"][0]["x"]) == 6
    assert len(last_day["data"][0]["x"]) == 1
    assert last_day["data"][0]["x"][0] == everything["data"][0]["x"][-1]
    custom = figure(
        check_page(web_client, f"/bridges/{bridge_id}?start=2026-12-02T00:00&end=2026-12-04T00:00"),
        "trend-figure",
    )
    assert custom["data"][0]["x"] == everything["data"][0]["x"][1:3]


def test_pattern_figure_matches_the_api(web_client: TestClient, story: dict) -> None:
    bridge_id = story["id"]
    html = check_page(web_client, f"/bridges/{bridge_id}")
    pattern = figure(html, "pattern-figure")
    api = web_client.get(f"/v1/bridges/{bridge_id}/daf-pattern").json()
    cells = {(c["sensor_code"], c["velocity_bin"]): c for c in api["cells"]}
    a1 = next(t for t in pattern["data"] if t.get("name") == "A1")
    width = api["velocity_bin_m_s"]
    for speed, mean in zip(a1["x"], a1["y"], strict=True):
        cell = cells[("A1", int(speed // width))]
        assert mean == pytest.approx(cell["mean_daf"])
    # The baseline band of group A pools the group's sensors; its centre lies among their means.
    baseline_a = next(t for t in pattern["data"] if t.get("name") == "baseline mean, A")
    for speed, mean in zip(baseline_a["x"], baseline_a["y"], strict=True):
        b = int(speed // width)
        members = [
            c for (code, vb), c in cells.items() if vb == b and c["group"] == "A" and c["baseline_count"]
        ]
        assert min(c["baseline_mean_daf"] for c in members) - 1e-12 <= mean
        assert mean <= max(c["baseline_mean_daf"] for c in members) + 1e-12


def test_passage_page_traces_and_dafs(web_client: TestClient, story: dict) -> None:
    passages = web_client.get(f"/v1/bridges/{story['id']}/passages?limit=1").json()["items"]
    passage = passages[0]
    html = check_page(web_client, f"/passages/{passage['id']}")
    for code, daf in passage["daf"].items():
        assert re.search(rf"<td>{code}</td><td>[A-C]</td><td class=\"num\">{daf:.4f}</td>", html), code
    traces = figure(html, "trace-figure")
    names = {t["name"] for t in traces["data"]}
    assert {"A1 total", "A1 static"} <= names
    assert "Strain (µε)" in traces["layout"]["yaxis"]["title"]["text"]


def test_baseline_page_bins(web_client: TestClient, story: dict) -> None:
    baseline = story["baseline"]
    html = check_page(web_client, f"/bridges/{story['id']}/baselines/{baseline['id']}")
    detail = web_client.get(f"/v1/bridges/{story['id']}/baselines/{baseline['id']}").json()
    assert html.count("<tr><td>") == len(detail["bins"])
    first = detail["bins"][0]
    assert f"{first['mean_daf']:.4f}" in html
    assert "Calibration" in html


def test_unknown_pages_are_404_html(web_client: TestClient) -> None:
    for url in ("/bridges/999", "/passages/999", "/bridges/999/baselines/1"):
        response = web_client.get(url)
        assert response.status_code == 404
        assert "Not found" in response.text


def test_docs_and_redoc_served_offline(web_client: TestClient) -> None:
    for url in ("/docs", "/redoc"):
        html = web_client.get(url).text
        scripts = re.findall(r"""(?:src|href)=["']([^"']+)["']""", html)
        assert scripts, html
        for asset in scripts:
            assert asset.startswith("/"), f"{url} loads {asset} from elsewhere"
            response = web_client.get(asset)
            assert response.status_code == 200 and len(response.content) > 1000, asset
    assert web_client.get("/openapi.json").status_code == 200
