"""``shm demo``: the whole product on one machine with nothing installed but Python.

SQLite database, the API with its in-process worker and the dashboard, and the simulator
feeding it through the same HTTP API a WIM vendor uses. The story, in three phases:

1. 240 healthy passages, from which a baseline is built and activated;
2. healthy traffic until at least one whole window after the baseline has closed (the DI a
   healthy bridge gives, to compare the damaged windows against);
3. traffic over the same bridge with a 30 % full-through crack, window after window.

The console shows one line per phase and per closed window (a window is closed once its end
has passed and the worker has processed every passage measured in it, so its DI is final);
the service's JSON logs go to ``var/shm.log`` unless ``SHM_LOG_JSON=true`` is set explicitly.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import uvicorn
from sqlalchemy.engine import make_url

from app.alerts.demo_receiver import DemoReceiver, setup_demo_alerting
from app.clock import iso_utc
from app.config import Settings
from app.logs import JsonFormatter

logger = logging.getLogger("shm.demo")

#: Healthy passages the baseline is built from (about 20 per speed bin over 15-18 m/s).
BASELINE_PASSAGES = 240
SPEED_RANGE_M_S = ("15", "18")
CRACK_SCENARIO = "paper_full_through_30"
#: A window is read this long after its end, so that passages stamped just before it have arrived.
CLOSE_GRACE_S = 2.0
LOG_FILE = Path("var/shm.log")


def demo_bridge_name(window_s: int) -> str:
    return f"Demo bridge (simulated, paper plate, {window_s} s windows)"


def _utc(moment: datetime) -> str:
    return moment.astimezone(UTC).strftime("%H:%M:%S")


def _parse(text: str) -> datetime:
    return datetime.fromisoformat(text.replace("Z", "+00:00"))


def _fmt(value: float | None, unit: str = "", digits: int = 1) -> str:
    return "—" if value is None else f"{value:.{digits}f}{unit}"


def configure_demo_logging(level: str, log_file: Path = LOG_FILE) -> str:
    """JSON logs to ``log_file``, unless ``SHM_LOG_JSON=true`` asks for them on stderr.

    Returns where the logs go, for the console header.
    """
    root = logging.getLogger()
    root.setLevel(level.upper())
    if os.environ.get("SHM_LOG_JSON", "").strip().lower() in ("1", "true", "yes", "on"):
        return "stderr (JSON, SHM_LOG_JSON=true)"
    log_file.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(log_file, encoding="utf-8")
    handler.setFormatter(JsonFormatter())
    root.handlers[:] = [handler]
    return str(log_file)


def reset_database(database_url: str) -> str:
    """Delete the demo's SQLite file (and its WAL); a server database is never dropped."""
    url = make_url(database_url)
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        raise SystemExit(
            "shm demo --reset only deletes a SQLite file; SHM_DATABASE_URL points elsewhere "
            f"({url.render_as_string(hide_password=True)})"
        )
    for suffix in ("", "-wal", "-shm"):
        Path(url.database + suffix).unlink(missing_ok=True)
    return url.database


def _sqlite_path(database_url: str) -> str | None:
    url = make_url(database_url)
    return url.database if url.get_backend_name() == "sqlite" else None


@dataclass
class WindowLine:
    """A closed window as the console shows it."""

    start: datetime
    end: datetime
    n_passages: int
    di_percent: float | None
    coverage: float | None
    phase: str
    # The damage score (when the service computes it), and the demo rule's threshold and state.
    score: float | None = None
    threshold: str | None = None
    state: str | None = None

    def text(self) -> str:
        return (
            f"window {_utc(self.start)}–{_utc(self.end)} UTC  passages {self.n_passages:4d}  "
            f"DI {_fmt(self.di_percent, ' %'):>8}  coverage {_fmt(None if self.coverage is None else 100 * self.coverage, ' %', 0):>6}  "
            f"score {_fmt(self.score, '', 2)}  threshold {self.threshold or '—'}  "
            f"state {self.state or '—'}  [{self.phase}]"
        )


def _feed_command(base_url: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "simulator.cli", "feed", "--url", base_url, *extra]


def _register(base_url: str, window_s: int) -> int:
    """The demo bridge's id; registering the same bridge again answers with the stored one."""
    done = subprocess.run(
        _feed_command(
            base_url,
            "--register",
            "--name",
            demo_bridge_name(window_s),
            "--window-s",
            str(window_s),
            "--count",
            "0",
            "--json",
            "--quiet",
        ),
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise RuntimeError(f"registering the demo bridge failed: {done.stderr.strip()}")
    return int(json.loads(done.stdout.strip().splitlines()[0])["bridge_id"])


class Story:
    """The three phases beside the server, and the console lines; stops its feed on exit."""

    def __init__(
        self,
        base_url: str,
        *,
        rate_hz: float,
        window_s: int,
        max_crack_windows: int,
        say: Callable[[str], None],
        on_finished: Callable[[], None],
    ) -> None:
        self.base_url = base_url
        self.rate_hz = rate_hz
        self.window_s = window_s
        self.max_crack_windows = max_crack_windows
        self.say = say
        self.on_finished = on_finished
        self.stop = threading.Event()
        self.child: subprocess.Popen[bytes] | None = None
        self.printed_until: datetime | None = None
        self.baseline_end: datetime | None = None
        self.alerting: DemoReceiver | None = None
        self.crack_from: datetime | None = None
        self.crack_windows = 0
        self.failed = False

    # ------------------------------------------------------------------ feed
    def _start_feed(self, bridge_id: int, count: int, seed: int, *extra: str) -> None:
        self._stop_feed()
        self.child = subprocess.Popen(
            _feed_command(
                self.base_url,
                "--bridge-id",
                str(bridge_id),
                "--count",
                str(count),
                "--rate",
                str(self.rate_hz),
                "--speed-min",
                SPEED_RANGE_M_S[0],
                "--speed-max",
                SPEED_RANGE_M_S[1],
                "--seed",
                str(seed),
                "--quiet",
                "--json",
                *extra,
            ),
            stdout=subprocess.DEVNULL,
        )

    def _feed_running(self) -> bool:
        return self.child is not None and self.child.poll() is None

    def _stop_feed(self) -> None:
        if self._feed_running():
            assert self.child is not None
            self.child.terminate()
            self.child.wait(timeout=10)

    # ------------------------------------------------------------------ windows
    def _settled_before(self, client: httpx.Client, bridge_id: int, end: datetime) -> bool:
        """No passage measured before ``end`` still waits for the worker."""
        for status in ("queued", "processing"):
            response = client.get(
                f"/v1/bridges/{bridge_id}/passages",
                params={"status": status, "end": iso_utc(end), "limit": 1},
            )
            response.raise_for_status()
            if response.json()["items"]:
                return False
        return True

    def _closed_windows(self, client: httpx.Client, bridge_id: int) -> list[dict[str, Any]]:
        now = datetime.now(UTC)
        params: dict[str, Any] = {"limit": 2000}
        if self.printed_until is not None:
            params["start"] = iso_utc(self.printed_until)
        response = client.get(f"/v1/bridges/{bridge_id}/damage-index", params=params)
        response.raise_for_status()
        closed = [
            w
            for w in response.json()["windows"]
            if _parse(w["window_end"]) + timedelta(seconds=CLOSE_GRACE_S) <= now
            and (self.printed_until is None or _parse(w["window_start"]) >= self.printed_until)
        ]
        if not closed or not self._settled_before(client, bridge_id, _parse(closed[-1]["window_end"])):
            return []
        return closed

    def _phase_of(self, start: datetime, end: datetime) -> str:
        """Which traffic a window holds, from the phase boundaries in time."""
        baseline_end, crack_from = self.baseline_end, self.crack_from
        parts = []
        if baseline_end is None or start < baseline_end:
            parts.append("baseline traffic")
        if baseline_end is not None and end > baseline_end and (crack_from is None or start < crack_from):
            parts.append("healthy")
        if crack_from is not None and end > crack_from:
            parts.append("crack")
        return ", then ".join(parts)

    def _report_windows(self, client: httpx.Client, bridge_id: int) -> None:
        for w in self._closed_windows(client, bridge_id):
            start, end = _parse(w["window_start"]), _parse(w["window_end"])
            phase = self._phase_of(start, end)
            if phase == "crack":
                self.crack_windows += 1
            line = WindowLine(start, end, w["n_passages"], w["di_percent"], w["coverage"], phase)
            line.score = w.get("damage_score")
            line.threshold, line.state = self._rule_state(client, bridge_id, w.get("damage_score_threshold"))
            self.say(line.text())  # the receiver prints each webhook it gets, signature checked
            self.printed_until = end

    def _rule_state(
        self, client: httpx.Client, bridge_id: int, calibrated_threshold: float | None
    ) -> tuple[str | None, str | None]:
        """The demo rule's threshold (with its indicator) and state, once the rule exists;
        an ``auto`` threshold shows the calibrated value it stands for."""
        if self.alerting is None:
            return None, None
        rules = client.get(f"/v1/bridges/{bridge_id}/alert-rules").json().get("items", [])
        if not rules:
            return None, None
        rule = rules[0]
        unit = " %" if rule["indicator"] != "damage_score" else ""
        threshold = rule["threshold"]
        if threshold == "auto":
            value = "—" if calibrated_threshold is None else f"{calibrated_threshold:.2f}"
            return f"{value} (auto, {rule['indicator']})", rule["state"]
        return f"{threshold}{unit} ({rule['indicator']})", rule["state"]

    def _wait(self, client: httpx.Client, bridge_id: int, until: Callable[[], bool]) -> None:
        while not self.stop.is_set() and not until():
            self._report_windows(client, bridge_id)
            self.stop.wait(0.5)

    # ------------------------------------------------------------------ phases
    def _build_baseline(
        self, client: httpx.Client, bridge_id: int, started: datetime
    ) -> dict[str, Any] | None:
        """Baseline over phase 1; the service answers 409 until the worker is through it."""
        body = {
            "name": f"healthy {started:%Y-%m-%d %H:%M:%S}",
            "start": iso_utc(started),
            "end": iso_utc(datetime.now(UTC)),
            "activate": True,
        }
        while not self.stop.is_set():
            response = client.post(f"/v1/bridges/{bridge_id}/baselines", json=body)
            if response.status_code != 409:
                response.raise_for_status()
                result: dict[str, Any] = response.json()
                return result
            self.stop.wait(float(response.headers.get("retry-after", "1")))
        return None

    def _next_boundary(self, moment: datetime) -> datetime:
        seconds = moment.timestamp()
        return datetime.fromtimestamp((seconds // self.window_s + 1) * self.window_s, UTC)

    def run(self) -> None:
        try:
            with httpx.Client(base_url=self.base_url, timeout=30) as client:
                self._run(client)
        except Exception as exc:
            logger.exception("demo story stopped")
            self.say(f"the demo stopped: {type(exc).__name__}: {exc} (details in the log)")
            self.failed = True
            self.on_finished()
        finally:
            self._stop_feed()

    @staticmethod
    def _service_up(client: httpx.Client) -> bool:
        try:
            return client.get("/healthz").status_code == 200
        except httpx.TransportError:
            return False

    def _run(self, client: httpx.Client) -> None:
        deadline = time.monotonic() + 60
        while not self._service_up(client):  # the port opens once the app's start-up is done
            if time.monotonic() > deadline:
                raise RuntimeError("the service did not start")
            time.sleep(0.2)
        bridge_id = _register(self.base_url, self.window_s)
        self.say(f"bridge {bridge_id}: {self.base_url}/bridges/{bridge_id}")
        existing = client.get(f"/v1/bridges/{bridge_id}/damage-index", params={"limit": 1}).json()["windows"]
        if existing:
            self.say("this database already holds demo data: reusing it (shm demo --reset starts empty)")
        started = datetime.now(UTC) - timedelta(seconds=1)
        self.printed_until = self._next_boundary(started) - timedelta(seconds=self.window_s)

        count = BASELINE_PASSAGES
        self.say(
            f"phase 1/3  healthy traffic for the baseline: {count} passages at up to {self.rate_hz:g}/s "
            f"(DI windows of {self.window_s} s)"
        )
        self._start_feed(bridge_id, count, int(time.time()))
        self._wait(client, bridge_id, lambda: not self._feed_running())
        if self.stop.is_set():
            return
        baseline = self._build_baseline(client, bridge_id, started)
        if baseline is None:
            return
        self.baseline_end = _parse(baseline["end"])
        self.say(
            f"baseline “{baseline['name']}” built from {baseline['n_passages']} passages "
            f"({baseline['n_bins']} sensor-bin cells, class {baseline['vehicle_class']}) and activated"
        )
        # The rule and its loopback webhook receiver, now that a baseline (and its calibration) exists.
        self.alerting = setup_demo_alerting(self.base_url, bridge_id, print_fn=self.say)

        healthy_until = self._next_boundary(datetime.now(UTC)) + timedelta(seconds=self.window_s)
        self.say(
            f"phase 2/3  healthy traffic until {_utc(healthy_until)} UTC: "
            "at least one whole window after the baseline"
        )
        self._start_feed(bridge_id, 10_000_000, int(time.time()) + 1)
        self._wait(client, bridge_id, lambda: datetime.now(UTC) >= healthy_until)
        if self.stop.is_set():
            return

        self.crack_from = healthy_until  # the healthy feed stops here, the cracked one starts
        self.say("phase 3/3  traffic over a 30 % full-through crack from now on (Ctrl-C stops)")
        self._start_feed(bridge_id, 10_000_000, int(time.time()) + 2, "--scenario", CRACK_SCENARIO)
        limit = self.max_crack_windows
        self._wait(client, bridge_id, lambda: limit > 0 and self.crack_windows >= limit)
        if limit > 0 and self.crack_windows >= limit:
            self.say(f"{self.crack_windows} window(s) over the crack shown: stopping (--max-windows)")
            self.on_finished()

    def close(self) -> None:
        self.stop.set()
        self._stop_feed()
        if self.alerting is not None:
            self.alerting.stop()


def _port_problem(host: str, port: int) -> str | None:
    """Why the server could not listen there (checked first: uvicorn's own error goes to the log)."""
    with socket.socket() as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            return exc.strerror or str(exc)
    return None


def run_demo(
    settings: Settings,
    *,
    host: str,
    port: int,
    rate_hz: float,
    window_s: int,
    reset: bool = False,
    max_windows: int = 0,
) -> int:
    def say(text: str) -> None:
        print(f"[{datetime.now(UTC):%H:%M:%S}] {text}", flush=True)

    base_url = f"http://{host}:{port}"
    problem = _port_problem(host, port)
    if problem:
        print(
            f"shm demo: cannot listen on {host}:{port}: {problem} (choose another with --port)",
            file=sys.stderr,
        )
        return 2
    print(f"\n  Dashboard:  {base_url}/   (API docs {base_url}/docs)", flush=True)
    log_target = configure_demo_logging(settings.log_level)
    database = _sqlite_path(settings.database_url) or make_url(settings.database_url).render_as_string(
        hide_password=True
    )
    if reset:
        reset_database(settings.database_url)
        state = "emptied (--reset)"
    else:
        path = _sqlite_path(settings.database_url)
        state = "reused if it holds data" if path is None or Path(path).exists() else "new"
    print(f"  Database:   {database} ({state})\n  Logs:       {log_target}\n  Ctrl-C stops everything.\n")
    # Imported here, after the logs are sent to their file: alembic logs as it is imported.
    from app.db.migrate import upgrade_to_head
    from app.main import create_app

    upgrade_to_head(settings.database_url)
    # The demo's webhook receiver listens on loopback, which the service refuses by default;
    # the embedded worker's process logs where this one does.
    settings = settings.model_copy(
        update={
            "webhook_allow_loopback": True,
            "log_file": None if log_target.startswith("stderr") else log_target,
        }
    )
    app = create_app(settings, run_worker=True)
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_config=None, access_log=False))

    def finished() -> None:
        server.should_exit = True

    story = Story(
        base_url,
        rate_hz=rate_hz,
        window_s=window_s,
        max_crack_windows=max_windows,
        say=say,
        on_finished=finished,
    )
    feeder = threading.Thread(target=story.run, name="shm-demo-story", daemon=True)
    feeder.start()
    try:
        server.run()
    finally:
        story.close()
    return 1 if story.failed else 0
