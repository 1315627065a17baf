"""Ingestion throughput over HTTP: passages of 15 sensors x 2,000 samples into PostgreSQL.

Starts one real uvicorn server process (``app.main:create_app --factory``, worker off; then, with
``--api-processes N``, N ``shm serve --reuse-port`` processes sharing one port, the README's
stateless replicas) on
127.0.0.1 and a free port, against a fresh PostgreSQL database that this script creates and
migrates (falls back to SQLite, with a note, when PostgreSQL is unreachable). A client with a
few concurrent keep-alive connections (asyncio; a minimal HTTP/1.1 writer, since httpx's own
CPU, ~2 ms per 370 KB post, is taken from the server on a 2-core machine; httpx also shown)
posts N pre-serialised passages and reports passages/s, p50/p95 latency and CPU ms per
passage of the server process, of the client and of the PostgreSQL backends serving the
server, beside:

* the target, 250 passages/s (JSON arrays) and, for traces sent as base64 of little-endian
  float32 (``strain_encoding: "f32le-base64"``, run beside the JSON one on the same database),
  400 passages/s at no more than half the JSON path's server CPU per passage;
* the same server on SQLite (a baseline measured in the same run);
* the parse step alone, per passage: FastAPI's default body path (``json.loads`` + pydantic on
  Python objects, ``list[float]``) against ours (orjson + strict model + float32 array).
* the two ratios the targets state, server CPU over the floor (parse + validate + encode +
  insert in this process, no HTTP) and f32le-base64 over JSON, in rounds that measure both
  sides of each back to back (`interleaved_ratios`).

With ``--baseline-rev REV`` it prints only the CPU per passage of this tree against REV's (a
temporary git worktree served by this venv, on a database its own migrations built), both
encodings, in alternating rounds: the server process's, and its PostgreSQL backends'.
With ``--event-loop-ab`` it prints only passages/s and server CPU per passage with small
passages stored on the event loop (the default) against ``SHM_INGEST_ON_EVENT_LOOP_MAX_SAMPLES=0``
(a worker thread), alternating, on ``--api-processes`` processes and ``--api-concurrency``
connections.

Client and server share this machine's cores, so the HTTP figures are a lower bound for the
server alone. Run: ``.venv/bin/python bench/bench_ingest.py [--passages 600] [--concurrency 4]``
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import binascii
import contextlib
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# One BLAS thread, as the service's processes run (app/__init__.py sets it; numpy reads it when
# it loads its BLAS, so before numpy is imported).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import httpx
import numpy as np
import orjson
import psycopg
import pybase64
from pg_scratch import create_database, drop_database
from pydantic import BaseModel, ConfigDict
from sqlalchemy import make_url, text

from app.api.passages import _ingest_and_commit
from app.api.schemas.bridges import BridgeCreate
from app.api.schemas.common import validate_object
from app.api.schemas.json_body import check_value_count, parse_passage_json
from app.api.schemas.passages import PassageIn
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.migrate import upgrade_to_head
from app.services.bridges import create_bridge
from app.services.ingestion import SensorCodeCache, prepare_passage
from tests.synthetic import bridge_body, passage_body

TARGET_PER_S = 250.0  # issue 6 (150/s was the first target)
TARGET_COMPACT_PER_S = 400.0
TARGET_FLOOR_RATIO = 1.5  # server CPU per passage over the floor (issue 6)
N_SAMPLES = 2000
DECIMALS = 9  # ~400 KB bodies, as the issue states
T0 = datetime(2026, 11, 1, tzinfo=UTC)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def postgres_database() -> tuple[str, str] | None:
    """A fresh migrated database: (name, url), or None if PostgreSQL does not answer."""
    try:
        return create_database("shm_bench_ingest")
    except Exception as exc:
        print(f"note: PostgreSQL unreachable ({type(exc).__name__}); PostgreSQL figures skipped")
        return None


def compact(body: dict) -> dict:
    """The passage with each trace as base64 of its little-endian float32 values."""
    traces = {
        code: base64.b64encode(np.asarray(series, dtype="<f4").tobytes()).decode("ascii")
        for code, series in body["strain_microstrain"].items()
    }
    return {**body, "strain_encoding": "f32le-base64", "strain_microstrain": traces}


def build_bodies(n: int, prefix: str, encoding: str = "json") -> list[bytes]:
    """N distinct passages (speed and seed vary), serialised once, outside the timed part."""
    bodies = []
    for k in range(n):
        body = passage_body(
            f"{prefix}-{k}",
            T0 + timedelta(seconds=37 * k),
            12.0 + (k % 60) * 0.3,
            n_samples=N_SAMPLES,
            noise_microstrain=0.2,
            seed=k,
            decimals=DECIMALS,
        )
        bodies.append(orjson.dumps(compact(body) if encoding == "f32le-base64" else body))
    return bodies


class Server:
    """The app served against `database_url` on a free loopback port; stopped by its own pids.

    One uvicorn process (``uvicorn_options`` passed on), or with
    ``reuse_port`` N > 0, N ``shm serve --reuse-port`` processes sharing the port, the kernel
    spreading connections among them (the README's replicas on one machine).
    """

    def __init__(
        self,
        database_url: str,
        uvicorn_options: tuple[str, ...] = (),
        tree: Path = ROOT,
        settings_env: dict[str, str] | None = None,
        reuse_port: int = 0,
    ) -> None:
        self.port = free_port()
        env = (
            os.environ | {"SHM_DATABASE_URL": database_url, "SHM_LOG_LEVEL": "WARNING"} | (settings_env or {})
        )
        command = [
            sys.executable,
            "-m",
            "uvicorn",
            "app.main:create_app",
            "--factory",
            "--host",
            "127.0.0.1",
            "--port",
            str(self.port),
            "--log-level",
            "warning",
            "--no-access-log",
            *uvicorn_options,
        ]
        if reuse_port:
            command = [
                sys.executable,
                "-m",
                "app.cli",
                "serve",
                "--no-worker",
                "--no-migrate",
                "--reuse-port",
            ]
            command += ["--host", "127.0.0.1", "--port", str(self.port)]
        if os.environ.get("SHM_BENCH_SERVER_SCRIPT"):  # e.g. a profiling wrapper, given the port
            command = [sys.executable, os.environ["SHM_BENCH_SERVER_SCRIPT"], str(self.port)]
        # `app` imported from `tree`
        self.processes = [subprocess.Popen(command, cwd=tree, env=env) for _ in range(max(reuse_port, 1))]
        self.base_url = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                ready = httpx.get(self.base_url + "/readyz", timeout=1).status_code == 200
            except httpx.HTTPError:
                ready = False
            if ready and self._listeners() >= len(self.processes):
                return
            time.sleep(0.2)
        self.stop()
        raise RuntimeError("the server did not become ready in 60 s")

    def _listeners(self) -> int:
        """Processes listening on the port: one socket per ``--reuse-port`` process (``ss``)."""
        if len(self.processes) == 1:
            return 1
        listing = subprocess.run(
            ["ss", "-ltnpH", f"sport = :{self.port}"], capture_output=True, text=True, check=False
        ).stdout
        return len(listing.splitlines())

    def connections_per_process(self) -> list[int]:
        """Established connections each server process holds now, largest first (``ss``)."""
        listing = subprocess.run(
            ["ss", "-tnpH", "state", "established", f"sport = :{self.port}"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout
        owners = [
            int(field.split("=", 1)[1])
            for field in listing.replace(",", " ").split()
            if field.startswith("pid=")
        ]
        return sorted((owners.count(process.pid) for process in self.processes), reverse=True)

    def cpu_s(self) -> float:
        """User + system CPU time so far of the server processes and their children (uvicorn's
        ``--workers`` processes), s (Linux /proc)."""
        return sum(_process_cpu_s(pid) for process in self.processes for pid in _process_tree(process.pid))

    def stop(self) -> None:
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def _process_cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:  # exited meanwhile
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _process_tree(pid: int) -> list[int]:
    """`pid` and its descendants."""
    pids, i = [pid], 0
    while i < len(pids):
        for task in Path(f"/proc/{pids[i]}/task").glob("*"):
            with contextlib.suppress(OSError):  # the task ended meanwhile
                pids += [int(c) for c in (task / "children").read_text().split()]
        i += 1
    return pids


class RawConnection:
    """A minimal keep-alive HTTP/1.1 client on asyncio streams.

    The bench shares two cores with the server; httpx spends ~2 ms of CPU per 370 KB post,
    which the server then lacks. Writing pre-built bytes costs a tenth of that, so the
    figures measure the server rather than the client (``--client httpx`` for comparison).
    """

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def post(self, path: str, body: bytes) -> int:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        assert self.reader is not None
        head = (
            f"POST {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
        ).encode()
        self.writer.write(head)
        self.writer.write(body)
        await self.writer.drain()
        status = int((await self.reader.readline()).split()[1])
        length, close = 0, False
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode("latin-1").partition(":")
            if name.lower() == "content-length":
                length = int(value)
            elif name.lower() == "connection" and value.strip().lower() == "close":
                close = True
        await self.reader.readexactly(length)
        if close:
            await self.close()
        return status

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            await self.writer.wait_closed()
        self.reader = self.writer = None


async def post_all(
    base_url: str, path: str, bodies: list[bytes], concurrency: int, client_kind: str = "raw"
) -> tuple[float, list[float], dict[int, int]]:
    """Post every body with `concurrency` connections: (wall s, latencies s, status counts)."""
    queue: asyncio.Queue[bytes] = asyncio.Queue()
    for body in bodies:
        queue.put_nowait(body)
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    url = httpx.URL(base_url)
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    headers = {"content-type": "application/json"}
    async with httpx.AsyncClient(base_url=base_url, limits=limits, timeout=60) as client:

        async def worker() -> None:
            raw = RawConnection(url.host, url.port or 80)
            try:
                while not queue.empty():
                    body = queue.get_nowait()
                    started = time.perf_counter()
                    if client_kind == "raw":
                        status = await raw.post(path, body)
                    else:
                        status = (await client.post(path, content=body, headers=headers)).status_code
                    latencies.append(time.perf_counter() - started)
                    statuses[status] = statuses.get(status, 0) + 1
            finally:
                await raw.close()

        started = time.perf_counter()
        await asyncio.gather(*(worker() for _ in range(concurrency)))
        wall = time.perf_counter() - started
    return wall, latencies, statuses


def run_http(
    label: str,
    database_url: str,
    n: int,
    concurrency: int,
    uvicorn_options: tuple[str, ...] = (),
    client_kind: str = "raw",
    encoding: str = "json",
    tree: Path = ROOT,
    settings_env: dict[str, str] | None = None,
    reuse_port: int = 0,
) -> dict[str, Any]:
    server = Server(database_url, uvicorn_options, tree, settings_env, reuse_port)
    try:
        bridge = httpx.post(
            server.base_url + "/v1/bridges", json=bridge_body(f"bench {uuid.uuid4().hex[:6]}")
        )
        bridge.raise_for_status()
        path = f"/v1/bridges/{bridge.json()['id']}/passages"
        warmup = build_bodies(20, f"warm-{label}", encoding)
        asyncio.run(post_all(server.base_url, path, warmup, concurrency, client_kind))
        bodies = build_bodies(n, label, encoding)
        backends_before = database_backends_cpu_s(database_url)
        cpu_before, client_before = server.cpu_s(), time.process_time()
        spread: list[list[int]] = []  # connections per process, a second into the run
        sampler = threading.Timer(1.0, lambda: spread.append(server.connections_per_process()))
        sampler.start()
        wall, latencies, statuses = asyncio.run(
            post_all(server.base_url, path, bodies, concurrency, client_kind)
        )
        sampler.cancel()
        server_cpu = server.cpu_s() - cpu_before
        client_cpu = time.process_time() - client_before
        database_cpu = sum(
            cpu - backends_before.get(pid, 0.0) for pid, cpu in database_backends_cpu_s(database_url).items()
        )
    finally:
        server.stop()
    if statuses != {202: n}:
        raise RuntimeError(f"{label}: unexpected statuses {statuses}")
    latencies_ms = sorted(1e3 * t for t in latencies)
    return {
        "per_s": n / wall,
        "p50_ms": statistics.median(latencies_ms),
        "p95_ms": latencies_ms[int(0.95 * (len(latencies_ms) - 1))],
        "body_kb": statistics.fmean(len(b) for b in bodies) / 1e3,
        "server_cpu_ms": 1e3 * server_cpu / n,
        "client_cpu_ms": 1e3 * client_cpu / n,
        "database_cpu_ms": 1e3 * database_cpu / n,
        "connections_per_process": spread[0] if spread else [],
    }


def database_backends_cpu_s(database_url: str) -> dict[int, float]:
    """CPU so far, s, of each PostgreSQL backend serving the URL's database (none on SQLite).

    The server's pool keeps its connections, so a backend's CPU between two readings is what
    it spent on the requests in between."""
    url = make_url(database_url)
    if not url.drivername.startswith("postgresql"):
        return {}
    with psycopg.connect(
        url.set(drivername="postgresql").render_as_string(hide_password=False)
    ) as connection:
        pids = connection.execute(
            "SELECT pid FROM pg_stat_activity WHERE datname = current_database() AND pid <> pg_backend_pid()"
        ).fetchall()
    return {pid: _process_cpu_s(pid) for (pid,) in pids}


class FastApiDefaultPassage(BaseModel):
    """What FastAPI's default path validates: a lax model on the output of ``json.loads``."""

    model_config = ConfigDict(extra="forbid")

    passage_id: str
    measured_at: datetime
    speed_m_s: float
    axle_weights_kn: list[float]
    axle_spacings_m: list[float]
    sampling_rate_hz: float
    strain_microstrain: dict[str, list[float]]
    temperature_c: float | None = None
    lane: int | None = None
    multiple_presence: bool = False


def parse_step_ms(bodies: list[bytes]) -> tuple[float, float]:
    """ms per passage: (FastAPI default path, ours incl. checks, digest and float32 array)."""

    codes = [s["code"] for s in bridge_body()["sensors"]]
    settings = Settings()
    now = datetime.now(UTC)

    def default_path(raw: bytes) -> object:
        return FastApiDefaultPassage.model_validate(json.loads(raw))

    def our_path(raw: bytes) -> object:
        body = validate_object(PassageIn, orjson.loads(raw), "A passage")
        return prepare_passage(body, codes, settings.max_samples_per_trace, now)

    results = []
    for path in (default_path, our_path):
        for raw in bodies[:5]:
            path(raw)
        started = time.perf_counter()
        for raw in bodies:
            path(raw)
        results.append(1e3 * (time.perf_counter() - started) / len(bodies))
    assert PassageIn.model_validate(orjson.loads(bodies[0]))
    return results[0], results[1]


@dataclass(frozen=True)
class Floor:
    """Per passage, ms: this process's CPU and its PostgreSQL backend's."""

    cpu_ms: float
    backend_cpu_ms: float


def base64_decode_us(repeats: int = 2000) -> tuple[float, float]:
    """µs per decode of one trace's base64: the standard library's strict decoder, and ours."""
    trace = np.random.default_rng(0).normal(0.0, 10.0, N_SAMPLES).astype("<f4").tobytes()
    text = base64.b64encode(trace).decode("ascii")
    timings = []
    for decode in (
        lambda: binascii.a2b_base64(text, strict_mode=True),
        lambda: pybase64.b64decode(text, validate=True),
    ):
        assert decode() == trace
        started = time.perf_counter()
        for _ in range(repeats):
            decode()
        timings.append(1e6 * (time.perf_counter() - started) / repeats)
    return timings[0], timings[1]


class FloorRunner:
    """The work itself per passage, in this process, without HTTP: the route's own steps
    (value count, parse, validate, encode, insert and commit, on the same database).

    The floor the issue states, "parse + validate + encode + insert": the server's CPU per
    passage over it is what HTTP, the middleware and the event loop add. Beside it, the CPU of
    the one PostgreSQL backend serving it. Its insert is the blocking one without a session
    (`ingestion.ingest_new_passage`), the leanest the service has; the server's event loop awaits
    the same statement instead.
    """

    def __init__(self, database_url: str, label: str, encoding: str = "json") -> None:
        self.settings = Settings(database_url=database_url)
        self.engine = build_engine(database_url, pool_size=1)
        self.factory = session_factory(self.engine)
        self.encoding, self.label, self.batches = encoding, label, 0
        with unit_of_work(self.factory) as session:
            registration = validate_object(BridgeCreate, bridge_body(f"floor {label}"), "A bridge")
            self.bridge_id = create_bridge(session, registration, self.settings)[0].id
        self.cache = SensorCodeCache()
        for raw in self._bodies(10):  # the sensor cache filled, the statement prepared
            self._ingest(raw)
        with self.engine.connect() as connection:  # the pool's one connection: the one ingest uses
            self.backend_pid = int(connection.scalar(text("SELECT pg_backend_pid()")))

    def _bodies(self, n: int) -> list[bytes]:
        self.batches += 1
        return build_bodies(n, f"floor-{self.label}-{self.batches}", self.encoding)

    def _ingest(self, raw: bytes) -> None:
        check_value_count(raw, self.settings.max_values_per_passage)
        _ingest_and_commit(self.factory, self.bridge_id, parse_passage_json(raw), self.settings, self.cache)

    def measure(self, n: int) -> Floor:
        bodies = self._bodies(n)
        backend_before, started = _process_cpu_s(self.backend_pid), time.process_time()
        for raw in bodies:
            self._ingest(raw)
        return Floor(
            cpu_ms=1e3 * (time.process_time() - started) / n,
            backend_cpu_ms=1e3 * (_process_cpu_s(self.backend_pid) - backend_before) / n,
        )

    def close(self) -> None:
        self.engine.dispose()


def interleaved_ratios(
    database_url: str, rounds: int, n: int, concurrency: int
) -> list[dict[tuple[str, str], float]]:
    """Per round, server CPU per passage over HTTP (one process) and the floor's, each encoding,
    measured back to back on one server and one floor connection: ms, keyed (what, encoding).

    The two sides of each ratio (server / floor, f32le-base64 / JSON) are taken seconds apart in
    every round, so a drift of the machine's speed (this one's moves by up to ~2x within
    minutes) falls on both; measured minutes apart, one drift decided the ratio. An even number
    of rounds lets each encoding go first equally often.
    """
    server = Server(database_url)
    floors = {encoding: FloorRunner(database_url, f"ratio-{encoding}", encoding) for encoding in ENCODINGS}
    try:
        bridge = httpx.post(
            server.base_url + "/v1/bridges", json=bridge_body(f"ratios {uuid.uuid4().hex[:6]}")
        )
        bridge.raise_for_status()
        path = f"/v1/bridges/{bridge.json()['id']}/passages"
        for encoding in ENCODINGS:
            asyncio.run(
                post_all(
                    server.base_url, path, build_bodies(20, f"warm-ratio-{encoding}", encoding), concurrency
                )
            )
        results = []
        for round_ in range(rounds):
            row: dict[tuple[str, str], float] = {}
            # The server phases first, then the floors: a floor phase (this process, CPU-bound)
            # ran right before every server phase. Which encoding goes first alternates by round.
            order = ENCODINGS if round_ % 2 == 0 else ENCODINGS[::-1]
            for encoding in order:
                bodies = build_bodies(n, f"ratio-{encoding}-{round_}", encoding)
                before = server.cpu_s()
                _wall, _latencies, statuses = asyncio.run(
                    post_all(server.base_url, path, bodies, concurrency)
                )
                row[("server", encoding)] = 1e3 * (server.cpu_s() - before) / n
                if statuses != {202: n}:
                    raise RuntimeError(f"ratios, {encoding}: unexpected statuses {statuses}")
            for encoding in order:
                measured = floors[encoding].measure(n)
                row[("floor", encoding)] = measured.cpu_ms
                row[("floor backend", encoding)] = measured.backend_cpu_ms
            results.append(row)
        return results
    finally:
        server.stop()
        for floor in floors.values():
            floor.close()


def print_ratios(results: list[dict[tuple[str, str], float]], n: int, concurrency: int) -> None:
    def line(label: str, values: list[float], target: str = "") -> None:
        shown = " ".join(f"{v:.2f}" for v in values)
        print(f"  {label:<50}{statistics.median(values):>7.2f}   {shown}{target}")

    print(
        f"server / floor and f32le-base64 / JSON: {len(results)} rounds, each {n} passages of each "
        f"encoding over HTTP (one process, {concurrency} connections) then {n} in-process (the floor: "
        "parse + validate + encode + insert), back to back; median, then each round:"
    )
    for encoding in ENCODINGS:
        server = [row[("server", encoding)] for row in results]
        floor = [row[("floor", encoding)] for row in results]
        line(f"{encoding}: server CPU ms/passage", server)
        line(f"{encoding}: floor CPU ms/passage", floor)
        line(
            f"{encoding}: floor's PostgreSQL CPU ms/passage",
            [row[("floor backend", encoding)] for row in results],
        )
        line(
            f"{encoding}: server / floor",
            [a / b for a, b in zip(server, floor, strict=True)],
            f"   (target <= {TARGET_FLOOR_RATIO}x)",
        )
    line(
        "f32le-base64 / JSON, server CPU per passage",
        [row[("server", "f32le-base64")] / row[("server", "json")] for row in results],
        "   (target <= 0.5x)",
    )


ENCODINGS = ("json", "f32le-base64")


def alternating_runs(
    configurations: dict[str, dict[str, Any]], n: int, concurrency: int, rounds: int
) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """`run_http`'s rows for each configuration (its keyword arguments, ``database_url`` among
    them) and encoding, in `rounds` alternating rounds, so a change of the machine's load falls
    on every configuration alike; keyed by (label, encoding), in round order."""
    results: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for round_ in range(rounds):
        for label, options in configurations.items():
            server_options = {key: value for key, value in options.items() if key != "database_url"}
            for encoding in ENCODINGS:
                tag = f"{label}-{encoding}-{round_}".replace(" ", "")
                row = run_http(
                    tag, options["database_url"], n, concurrency, encoding=encoding, **server_options
                )
                results.setdefault((label, encoding), []).append(row)
    return results


def compare_with_revision(revision: str, n: int, concurrency: int, rounds: int) -> None:
    """Server CPU per passage of this tree against `revision`'s, alternating, on PostgreSQL.

    `revision` is checked out into a temporary git worktree and served from there (by this
    venv, so on the same libraries), against a database migrated by its own migrations; each
    round runs both trees on both encodings, so a change of the machine's load falls on both.
    """
    with tempfile.TemporaryDirectory() as tmp:
        baseline_tree = Path(tmp) / "baseline"
        subprocess.run(
            ["git", "worktree", "add", "--detach", "-q", str(baseline_tree), revision], cwd=ROOT, check=True
        )
        databases = [
            create_database("shm_bench_ingest"),
            create_database("shm_bench_ingest_base", migrate=False),
        ]
        try:
            base_url = databases[1][1]
            subprocess.run(
                [
                    sys.executable,
                    "-c",
                    f"from app.db.migrate import upgrade_to_head; upgrade_to_head({base_url!r})",
                ],
                cwd=baseline_tree,
                check=True,
            )
            trees = {
                "this tree": {"database_url": databases[0][1], "tree": ROOT},
                revision[:10]: {"database_url": base_url, "tree": baseline_tree},
            }
            results = alternating_runs(trees, n, concurrency, rounds)
        finally:
            for name, _url in databases:
                drop_database(name)
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(baseline_tree)], cwd=ROOT, check=False
            )
    for what, title in (("server_cpu_ms", "server"), ("database_cpu_ms", "PostgreSQL backends'")):
        print(f"{title} CPU ms per passage, {rounds} alternating rounds of {n} passages (median, all runs):")
        for encoding in ENCODINGS:
            for label in trees:
                values = [row[what] for row in results[(label, encoding)]]
                print(
                    f"  {label:<12}{encoding:<14}{statistics.median(values):>8.2f}   "
                    f"{' '.join(f'{v:.2f}' for v in values)}"
                )
        for encoding in ENCODINGS:
            new, old = (statistics.median(row[what] for row in results[(label, encoding)]) for label in trees)
            print(f"  {encoding}: this tree / {revision[:10]} {new / old:.2f}x")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def compare_event_loop(n: int, api_processes: int, concurrency: int, rounds: int) -> None:
    """Passages/s and server CPU per passage with small passages stored on the event loop (the
    default) against ``SHM_INGEST_ON_EVENT_LOOP_MAX_SAMPLES=0`` (a worker thread), alternating,
    both encodings, `api_processes` API processes, on PostgreSQL."""
    name, url = create_database("shm_bench_ingest")
    reuse_port = api_processes if api_processes > 1 else 0
    settings = {
        "event loop": {"database_url": url, "reuse_port": reuse_port},
        "worker thread": {
            "database_url": url,
            "reuse_port": reuse_port,
            "settings_env": {"SHM_INGEST_ON_EVENT_LOOP_MAX_SAMPLES": "0"},
        },
    }
    try:
        results = alternating_runs(settings, n, concurrency, rounds)
    finally:
        drop_database(name)
    print(
        f"{api_processes} API process(es), {concurrency} connections, {rounds} alternating rounds of "
        f"{n} passages (median, then all runs)"
    )
    for encoding in ENCODINGS:
        for label in settings:
            runs = results[(label, encoding)]
            for what, unit in (("per_s", "passages/s"), ("server_cpu_ms", "server CPU ms/passage")):
                values = [run[what] for run in runs]
                print(
                    f"  {encoding:<14}{label:<15}{unit:<24}{statistics.median(values):>8.2f}   "
                    f"{' '.join(f'{v:.2f}' for v in values)}"
                )
        loop_cpu, thread_cpu = (
            statistics.median(run["server_cpu_ms"] for run in results[(label, encoding)])
            for label in settings
        )
        print(
            f"  {encoding}: server CPU per passage, event loop / worker thread {loop_cpu / thread_cpu:.2f}x"
        )
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passages", type=int, default=600)
    parser.add_argument("--concurrency", type=int, default=4)
    parser.add_argument("--skip-sqlite", action="store_true")
    parser.add_argument(
        "--api-processes",
        type=int,
        default=2,
        help="also measure PostgreSQL with this many API processes (shm serve --reuse-port; 1: skip)",
    )
    parser.add_argument(
        "--api-concurrency",
        type=int,
        default=16,
        help="connections for the several-process rows (default 16, 8 a process: each process "
        "waits on PostgreSQL part of the time, so it needs more requests in flight than one does)",
    )
    parser.add_argument(
        "--baseline-rev",
        help="only compare this tree's server CPU per passage with this git revision's, alternating",
    )
    parser.add_argument(
        "--event-loop-ab",
        action="store_true",
        help="only compare small passages stored on the event loop (the default) with a worker "
        "thread, alternating, --api-processes processes and --api-concurrency connections",
    )
    parser.add_argument(
        "--rounds", type=int, default=3, help="alternating rounds of --baseline-rev or --event-loop-ab"
    )
    parser.add_argument(
        "--ratio-rounds", type=int, default=6, help="rounds of the server / floor and encoding ratios"
    )
    parser.add_argument(
        "--ratio-passages",
        type=int,
        # 300, not 120: Linux counts a process's CPU in 10 ms ticks, so 120 compact passages
        # (~200 ms) read within +-5 %, and a ratio of two such readings within +-10 %.
        default=300,
        help="passages of each encoding and side a ratio round",
    )
    args = parser.parse_args()
    if args.event_loop_ab:
        compare_event_loop(args.passages, args.api_processes, args.api_concurrency, args.rounds)
        return
    if args.baseline_rev:
        compare_with_revision(args.baseline_rev, args.passages, args.concurrency, args.rounds)
        return

    print(
        f"ingestion over HTTP: {args.passages} passages of 15 sensors x {N_SAMPLES} samples, "
        f"{args.concurrency} connections, one uvicorn process, worker off; {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    default_ms, ours_ms = parse_step_ms(build_bodies(60, "parse"))
    print(
        f"parse step per passage: FastAPI default (json.loads + pydantic) {default_ms:.2f} ms, "
        f"ours (orjson + strict model + float32) {ours_ms:.2f} ms ({default_ms / ours_ms:.1f}x)"
    )

    stdlib_us, ours_us = base64_decode_us()
    print(
        f"base64 decode of one {N_SAMPLES}-sample float32 trace: binascii (strict) {stdlib_us:.1f} us, "
        f"pybase64 (validate) {ours_us:.1f} us"
    )

    rows: list[tuple[str, dict[str, Any]]] = []
    ratios: list[dict[tuple[str, str], float]] = []
    database = postgres_database()
    if database is not None:
        name, url = database
        try:
            ratios = interleaved_ratios(url, args.ratio_rounds, args.ratio_passages, args.concurrency)
            rows.append(("PostgreSQL", run_http("pg", url, args.passages, args.concurrency)))
            rows.append(
                (
                    "PostgreSQL, f32le-b64",
                    run_http("pg-b64", url, args.passages, args.concurrency, encoding="f32le-base64"),
                )
            )
            rows.append(
                (
                    "PostgreSQL, httpx",
                    run_http("pg-httpx", url, args.passages, args.concurrency, client_kind="httpx"),
                )
            )
            if args.api_processes > 1:
                # The README's deployment: stateless API processes, one a core, sharing the port
                # (`shm serve --reuse-port`); the GIL caps one process at about one core.
                for encoding, label in (("json", ""), ("f32le-base64", ", f32le-b64")):
                    rows.append(
                        (
                            f"PostgreSQL{label}, {args.api_processes} API, {args.api_concurrency} conn",
                            run_http(
                                f"pg-{encoding}-x{args.api_processes}",
                                url,
                                args.passages,
                                args.api_concurrency,
                                encoding=encoding,
                                reuse_port=args.api_processes,
                            ),
                        )
                    )
        finally:
            drop_database(name)
    if not args.skip_sqlite or database is None:
        with tempfile.TemporaryDirectory() as tmp:
            url = f"sqlite:///{tmp}/bench.sqlite3"
            upgrade_to_head(url)
            rows.append(("SQLite (baseline)", run_http("sqlite", url, args.passages, args.concurrency)))

    print(
        f"{'database, client':<40}{'passages/s':>12}{'p50 ms':>10}{'p95 ms':>10}{'body KB':>10}"
        f"{'server CPU ms/passage':>24}{'client CPU ms/passage':>24}{'PostgreSQL CPU ms/passage':>28}"
    )
    for label, row in rows:
        print(
            f"{label:<40}{row['per_s']:>12.1f}{row['p50_ms']:>10.1f}{row['p95_ms']:>10.1f}{row['body_kb']:>10.0f}"
            f"{row['server_cpu_ms']:>24.2f}{row['client_cpu_ms']:>24.2f}"
            f"{'' if label.startswith('SQLite') else format(row['database_cpu_ms'], '.2f'):>28}"
        )
    for label, row in rows:
        if len(row["connections_per_process"]) > 1:
            print(f"{label}: connections per process a second in {row['connections_per_process']}")
    print(f"{'target':<40}{TARGET_PER_S:>12.1f}")
    print(f"{'target, f32le-b64':<40}{TARGET_COMPACT_PER_S:>12.1f}{'':>30}{'<= half of JSON':>24}")
    by_label = dict(rows)
    if "PostgreSQL" in by_label:
        json_row, b64_row = by_label["PostgreSQL"], by_label["PostgreSQL, f32le-b64"]
        print(
            "f32le-base64 / JSON on PostgreSQL, the rows above: throughput "
            f"{b64_row['per_s'] / json_row['per_s']:.2f}x"
        )
    if ratios:
        print_ratios(ratios, args.ratio_passages, args.concurrency)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if database is None:
        print("note: measured on SQLite only; the target is stated for PostgreSQL")


if __name__ == "__main__":
    main()
