"""The dashboard in a real browser: Playwright driving the system Chromium against a live server.

Skipped with the reason when no Chromium is installed, except on CI (``CI`` set), where a
missing browser fails the run: ``.ci/run`` installs Debian's ``chromium``. Screenshots of
every page are saved under ``var/screenshots/`` (or ``$SHM_SCREENSHOT_DIR``).
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient

from app.config import Settings
from app.db.migrate import upgrade_to_head
from app.main import create_app
from tests.web.conftest import load_story

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOT_DIR = Path(os.environ.get("SHM_SCREENSHOT_DIR", ROOT / "var" / "screenshots"))
ON_CI = bool(os.environ.get("CI"))
LAPTOP = {"width": 1366, "height": 900}


def _chromium() -> str | None:
    for candidate in (os.environ.get("SHM_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium")):
        if candidate and Path(candidate).exists():
            return candidate
    return None


def _require_browser() -> tuple[Any, str]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # pragma: no cover - playwright is a test dependency
        reason = f"playwright is not installed ({exc})"
        if ON_CI:
            pytest.fail(reason)
        pytest.skip(reason)
    executable = _chromium()
    if executable is None:
        reason = "no Chromium at /usr/bin/chromium (apt-get install chromium); browser tests skipped"
        if ON_CI:
            pytest.fail("CI needs Chromium for the dashboard's browser tests: " + reason)
        pytest.skip(reason)
    return sync_playwright, executable


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass
class LiveSite:
    base_url: str
    bridge: dict
    api: httpx.Client


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveSite]:
    database_url = f"sqlite:///{tmp_path_factory.mktemp('browser') / 'shm.sqlite3'}"
    upgrade_to_head(database_url)
    settings = Settings(database_url=database_url)
    with TestClient(create_app(settings)) as loader:
        bridge = load_story(loader, alerts=True)
    port = _free_port()
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base_url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline, "server did not start"
        time.sleep(0.05)
    with httpx.Client(base_url=base_url, timeout=30) as api:
        yield LiveSite(base_url, bridge, api)
    server.should_exit = True
    thread.join(timeout=30)


@dataclass
class Visit:
    """What a page did in the browser: console errors and every request it made."""

    errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    sync_playwright, executable = _require_browser()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        yield browser
        browser.close()


@pytest.fixture
def page(browser: Any, site: LiveSite) -> Iterator[tuple[Any, Visit]]:
    context = browser.new_context(viewport=LAPTOP)
    page = context.new_page()
    visit = Visit()
    page.on("console", lambda m: visit.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: visit.errors.append(str(e)))
    page.on("request", lambda r: visit.requests.append(r.url))
    yield page, visit
    context.close()


def _open(page: Any, visit: Visit, site: LiveSite, path: str, shot: str, plots: list[str]) -> None:
    response = page.goto(site.base_url + path, wait_until="networkidle")
    assert response is not None and response.status == 200, path
    for plot in plots:
        page.wait_for_selector(f"#{plot}[data-rendered='true']", timeout=15_000)
    SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOT_DIR / f"{shot}.png"), full_page=True)
    assert visit.errors == [], visit.errors
    # blob: and data: URLs of the page's own origin are made in the browser (ReDoc's worker).
    local = (site.base_url + "/", "blob:" + site.base_url + "/", "data:")
    foreign = [url for url in visit.requests if not url.startswith(local)]
    assert foreign == [], f"requests left the host: {foreign}"


def test_bridges_list(page: tuple[Any, Visit], site: LiveSite) -> None:
    p, visit = page
    _open(p, visit, site, "/", "bridges", [])
    latest = site.api.get(f"/v1/bridges/{site.bridge['id']}/damage-index").json()["windows"][-1]
    assert p.locator(f"tr[data-bridge-id='{site.bridge['id']}'] td.di").inner_text() == (
        f"{latest['di_percent']:.2f} %"
    )


def test_bridge_page_plots_the_api_values(page: tuple[Any, Visit], site: LiveSite) -> None:
    p, visit = page
    bridge_id = site.bridge["id"]
    _open(p, visit, site, f"/bridges/{bridge_id}", "bridge", ["trend-plot", "pattern-plot"])
    windows = site.api.get(f"/v1/bridges/{bridge_id}/damage-index").json()["windows"]
    plotted = p.evaluate("document.getElementById('trend-plot').data[0].y")
    assert plotted == pytest.approx([w["di_percent"] for w in windows])
    # Drawn, not only handed to Plotly: one marker per window on the overall trace.
    markers = p.locator("#trend-plot .scatterlayer .trace").first.locator(".points path")
    assert markers.count() == len(windows)
    pattern = site.api.get(f"/v1/bridges/{bridge_id}/daf-pattern").json()
    a1 = p.evaluate("document.getElementById('pattern-plot').data.find(t => t.name === 'A1').y")
    assert sorted(a1) == pytest.approx(
        sorted(c["mean_daf"] for c in pattern["cells"] if c["sensor_code"] == "A1" and c["count"])
    )


def _window_centre(event: dict) -> str:
    """The plot's x of an event: its window's centre as naive UTC (what the page hands Plotly)."""
    start = datetime.fromisoformat(event["window_start"].replace("Z", "+00:00"))
    end = datetime.fromisoformat(event["window_end"].replace("Z", "+00:00"))
    return (start + (end - start) / 2).strftime("%Y-%m-%d %H:%M:%S")


def test_alert_markers_are_the_api_events(page: tuple[Any, Visit], site: LiveSite) -> None:
    p, visit = page
    bridge_id = site.bridge["id"]
    _open(p, visit, site, f"/bridges/{bridge_id}?range=all", "bridge-alerts", ["trend-plot"])
    events = site.api.get(f"/v1/bridges/{bridge_id}/alerts", params={"limit": 1000}).json()["items"]
    expected = sorted(
        (
            e["id"],
            e["to_state"],
            "y3" if e["indicator"] == "damage_score" else "y",
            _window_centre(e),
            e["value"],
        )
        for e in events
        if e["to_state"] in ("firing", "resolved", "no_data", "error")
    )
    # What Plotly holds after drawing (its own copy of the data), one row per marker.
    plotted = p.evaluate(
        """Array.from(document.getElementById('trend-plot').data)
             .filter(t => t.name.startsWith('alert: '))
             .flatMap(t => t.x.map((x, i) => [t.customdata[i][0], t.name.slice(7), t.yaxis, x, t.y[i]]))"""
    )
    assert len(expected) == 10 and {row[1] for row in expected} == {"firing", "resolved", "no_data", "error"}
    assert sorted(tuple(row) for row in plotted) == [tuple(row) for row in expected]
    # Drawn: each state has its legend entry, and every marker is a drawn point.
    legend = p.evaluate(
        "Array.from(document.querySelectorAll('#trend-plot .legend .legendtext')).map(t => t.textContent)"
    )
    assert {"alert: firing", "alert: resolved", "alert: no_data", "alert: error"} <= set(legend)
    drawn = p.evaluate(
        """Array.from(document.querySelectorAll('#trend-plot .scatterlayer .trace'))
             .filter(g => (g.__data__ && g.__data__[0] && g.__data__[0].trace.name || '').startsWith('alert: '))
             .reduce((n, g) => n + g.querySelectorAll('.points path').length, 0)"""
    )
    assert drawn == len(expected)


def test_time_range_control_changes_the_plot(page: tuple[Any, Visit], site: LiveSite) -> None:
    p, visit = page
    bridge_id = site.bridge["id"]
    _open(p, visit, site, f"/bridges/{bridge_id}", "bridge-all", ["trend-plot"])
    before = p.evaluate("document.getElementById('trend-plot').data[0].x.length")
    p.click("a[data-range='1d']")
    p.wait_for_url("**range=1d")
    p.wait_for_selector("#trend-plot[data-rendered='true']")
    after = p.evaluate("document.getElementById('trend-plot').data[0].x.length")
    assert (before, after) == (6, 1)
    SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
    p.screenshot(path=str(SCREENSHOT_DIR / "bridge-1d.png"), full_page=True)
    assert visit.errors == []


def test_passage_page(page: tuple[Any, Visit], site: LiveSite) -> None:
    p, visit = page
    passage = site.api.get(f"/v1/bridges/{site.bridge['id']}/passages?limit=1").json()["items"][0]
    _open(p, visit, site, f"/passages/{passage['id']}", "passage", ["trace-plot"])
    names = p.evaluate("document.getElementById('trace-plot').data.map(t => t.name)")
    assert "A1 total" in names and "A1 static" in names
    total = p.evaluate("document.getElementById('trace-plot').data.find(t => t.name === 'A1 total').y")
    static = p.evaluate("document.getElementById('trace-plot').data.find(t => t.name === 'A1 static').y")
    # DAF = peak total / peak static: the plotted curves give back the API's DAF.
    assert max(total) / max(static) == pytest.approx(passage["daf"]["A1"], rel=1e-3)


def test_baseline_page(page: tuple[Any, Visit], site: LiveSite) -> None:
    p, visit = page
    baseline = site.bridge["baseline"]
    _open(
        p,
        visit,
        site,
        f"/bridges/{site.bridge['id']}/baselines/{baseline['id']}",
        "baseline",
        ["baseline-plot"],
    )
    detail = site.api.get(f"/v1/bridges/{site.bridge['id']}/baselines/{baseline['id']}").json()
    n_points = p.evaluate("document.getElementById('baseline-plot').data.reduce((n, t) => n + t.y.length, 0)")
    assert n_points == len(detail["bins"])


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_api_docs_render_offline(page: tuple[Any, Visit], site: LiveSite, path: str) -> None:
    p, visit = page
    _open(p, visit, site, path, path.strip("/"), [])
    selector = ".swagger-ui .info" if path == "/docs" else "redoc, .api-content"
    p.wait_for_selector(selector, timeout=15_000)
    assert "Bridge DAF monitor" in p.content()
