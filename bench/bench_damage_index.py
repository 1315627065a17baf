"""``GET /v1/bridges/{id}/damage-index`` and baseline activation over 365 daily windows.

Builds a bridge with a year of daily windows (accumulators for 15 sensors x 40
velocity bins per window: 219,000 rows, an active baseline), starts ``shm serve
--no-worker`` on loopback and times the request. Beside it, in the same run: the HTTP
floor (``GET /healthz``), and a baseline activation (lock the bridge and its windows,
recompute and store the 365 windows' DI; rolled back each time), wall time and CPU
(this process plus, on PostgreSQL, its server backend, from /proc). The GET is timed three
ways: the year unchanged between requests; the last window rewritten before each (what the
worker does to a live bridge's current day); every window rewritten before each (as after an
activation: no view of this process's window cache, ``app.services.window_cache``, stands).
Targets: damage-index p50 under 10 ms; activation under 200 ms.
Run: .venv/bin/python bench/bench_damage_index.py [--sqlite]
"""

from __future__ import annotations

import argparse
import gc
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# One BLAS thread, as the service's processes run (app/__init__.py sets it; numpy reads it when
# it loads its BLAS, so before numpy is imported).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import httpx
import numpy as np
from pg_scratch import create_database, drop_database
from sqlalchemy import insert, text

from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.migrate import upgrade_to_head
from app.db.models import Baseline, Bridge, DamageWindow, WindowAccumulator
from app.services import views
from app.services.baselines import activate_baseline
from app.services.damage_index import refresh_windows
from tests.factories import add_active_baseline, make_bridge

TARGET_MS = 10.0
TARGET_ACTIVATION_MS = 200.0
CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
N_WINDOWS = 365
N_BINS = 40
T0 = datetime(2026, 1, 1, tzinfo=UTC)


def database(use_sqlite: bool) -> tuple[str, callable]:  # type: ignore[valid-type]
    if use_sqlite:
        path = Path(tempfile.mkdtemp()) / "bench.sqlite3"
        url = f"sqlite:///{path}"
        upgrade_to_head(url)
        return url, lambda: None
    name, url = create_database()
    return url, lambda: drop_database(name)


def load_year(factory) -> int:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    now = datetime.now(UTC)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, min_passages_per_bin=3)
        add_active_baseline(session, bridge, T0, lambda b: 1.1 + 0.05 * np.sin(b / 3), n_bins=N_BINS)
        windows, cells = [], []
        for day in range(N_WINDOWS):
            start = T0 + timedelta(days=day)
            windows.append(
                {
                    "bridge_id": bridge.id,
                    "window_start": start,
                    "window_end": start + timedelta(days=1),
                    "n_passages": 200,
                    "di_by_group_percent": {},
                    "n_bins": 0,
                    "n_cells": 0,
                    "updated_at": now,
                    **f1_and_temperature_sums(rng, n_passages=200),
                }
            )
            for s in bridge.sensors:
                counts = rng.integers(1, 10, size=N_BINS)
                means = 1.1 + 0.05 * np.sin(np.arange(N_BINS) / 3) + rng.normal(0, 0.01, N_BINS)
                cells += [
                    {
                        "bridge_id": bridge.id,
                        "window_start": start,
                        "vehicle_class": "1+1+3",
                        "sensor_id": s.id,
                        "velocity_bin": 40 + b,
                        "count": int(n),
                        "sum_daf": float(n * m),
                        "sum_sq_daf": float(n * m * m),
                    }
                    for b, (n, m) in enumerate(zip(counts, means))
                ]
        session.execute(insert(DamageWindow), windows)
        session.execute(insert(WindowAccumulator), cells)
        session.flush()
        refresh_windows(session, bridge, None, now)
    with factory() as session:
        if session.get_bind().dialect.name == "postgresql":
            # Planner statistics, as autovacuum keeps them for tables that filled over a year.
            session.execute(text("ANALYZE"))
            session.commit()
    return bridge.id


def f1_and_temperature_sums(rng: np.random.Generator, n_passages: int) -> dict[str, float]:
    """A day's f1 sums (estimates 4.00 +- 0.02 Hz) and temperatures, as the worker stores them."""
    f1_hz = rng.normal(4.0, 0.02, n_passages)
    weights_per_hz2 = np.full(n_passages, 1 / 0.02**2)
    return {
        "f1_count": n_passages,
        "f1_sum_weight_per_hz2": float(weights_per_hz2.sum()),
        "f1_sum_weighted_per_hz": float(weights_per_hz2 @ f1_hz),
        "f1_sum_weighted_sq": float(weights_per_hz2 @ f1_hz**2),
        "temperature_count": n_passages,
        "temperature_sum_c": float(rng.normal(10.0, 3.0, n_passages).sum()),
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed_gets(
    client: httpx.Client, path: str, n: int, before: Callable[[int], None] | None = None
) -> list[float]:
    """Wall ms of `n` GETs of `path`; ``before(i)`` runs untimed before the i-th."""
    times = []
    for i in range(n):
        if before is not None:
            before(i)
        started = time.perf_counter()
        response = client.get(path)
        times.append((time.perf_counter() - started) * 1e3)
        response.raise_for_status()
    return times


def rewriter(engine, bridge_id: int, every_window: bool) -> Callable[[int], None]:  # type: ignore[no-untyped-def]
    """A write the worker makes between two reads: the current (last) window's counts, or,
    as an activation does, every window's; committed, so each read sees new row versions."""

    def rewrite(i: int) -> None:
        which = (
            ""
            if every_window
            else "AND window_start = (SELECT max(window_start) FROM damage_windows WHERE bridge_id = :b)"
        )
        with engine.begin() as connection:
            connection.execute(
                text(f"UPDATE damage_windows SET n_passages = n_passages + 1 WHERE bridge_id = :b {which}"),
                {"b": bridge_id},
            )

    return rewrite


def view_cache_bytes_per_window(factory, bridge_id: int) -> tuple[int, float]:  # type: ignore[no-untyped-def]
    """(views kept, bytes a kept view holds) after one page of the year read into an empty
    window cache in this process (tracemalloc: what stays allocated once the page is gone)."""
    views.WINDOW_VIEWS.clear()
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    with factory() as session:
        page = views.damage_index_page(session, bridge_id, None, None, None, N_WINDOWS)
        del page
    gc.collect()
    kept = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    n_kept = len(views.WINDOW_VIEWS)
    return n_kept, kept / n_kept if n_kept else 0.0


def backend_cpu_s(pid: int | None) -> float:
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S


process_cpu_s = backend_cpu_s  # the same /proc reading, for the server process


def backend_pids(engine, url: str) -> list[int]:  # type: ignore[no-untyped-def]
    if url.startswith("sqlite"):
        return []
    with engine.connect() as connection:
        return list(
            connection.execute(
                text(
                    "SELECT pid FROM pg_stat_activity WHERE datname = current_database() "
                    "AND pid <> pg_backend_pid()"
                )
            ).scalars()
        )


def machine_cpu_s() -> float:
    """CPU time of every process on the machine so far (/proc/stat: user, nice, system), s."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:4]
    return sum(int(f) for f in fields) * CLOCK_TICK_S


def activation_ms(factory, bridge_id: int, n: int) -> tuple[list[float], list[float], list[float]]:  # type: ignore[no-untyped-def]
    """Wall, CPU (client + server backend) and machine CPU ms of activating the bridge's baseline again.

    The machine's CPU counts PostgreSQL's parallel workers too (and whatever else runs).
    """
    walls, cpus, machine = [], [], []
    for _ in range(n):
        with factory() as session:
            bridge = session.get(Bridge, bridge_id)
            baseline = session.get(Baseline, bridge.active_baseline_id)
            pid = (
                session.scalar(text("SELECT pg_backend_pid()"))
                if session.get_bind().dialect.name == "postgresql"
                else None
            )
            server, cpu, started = backend_cpu_s(pid), time.process_time(), time.perf_counter()
            everything = machine_cpu_s()
            activate_baseline(session, bridge, baseline, datetime.now(UTC))
            walls.append((time.perf_counter() - started) * 1e3)
            cpus.append((time.process_time() - cpu + backend_cpu_s(pid) - server) * 1e3)
            machine.append((machine_cpu_s() - everything) * 1e3)
            session.rollback()
    return walls, cpus, machine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sqlite", action="store_true", help="SQLite instead of PostgreSQL")
    parser.add_argument("--requests", type=int, default=50)
    parser.add_argument("--activations", type=int, default=10)
    args = parser.parse_args()
    url, drop = database(args.sqlite)
    engine = build_engine(url)
    factory = session_factory(engine)
    port = free_port()
    server = None
    try:
        bridge_id = load_year(factory)
        env = {**os.environ, "SHM_DATABASE_URL": url, "SHM_LOG_LEVEL": "WARNING"}
        server = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--no-worker", "--port", str(port)], env=env
        )
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as client:
            for _ in range(300):  # up to 30 s: a loaded machine starts the server slowly
                try:
                    if client.get("/healthz").status_code == 200:
                        break
                except httpx.TransportError:
                    time.sleep(0.1)
            path = f"/v1/bridges/{bridge_id}/damage-index"
            body = client.get(path).json()
            assert len(body["windows"]) == N_WINDOWS and body["windows"][0]["di_percent"] is not None
            timed_gets(client, path, 5)  # warm up
            cpu_before = process_cpu_s(server.pid) + sum(map(backend_cpu_s, backend_pids(engine, url)))
            stored = timed_gets(client, path, args.requests)
            cpu_after = process_cpu_s(server.pid) + sum(map(backend_cpu_s, backend_pids(engine, url)))
            get_cpu_ms = (cpu_after - cpu_before) / args.requests * 1e3
            floor = timed_gets(client, "/healthz", args.requests)
            one_new = timed_gets(client, path, args.requests, rewriter(engine, bridge_id, every_window=False))
            all_new = timed_gets(client, path, args.requests, rewriter(engine, bridge_id, every_window=True))
        walls, cpus, machine = activation_ms(factory, bridge_id, args.activations)
        n_kept, view_bytes = view_cache_bytes_per_window(factory, bridge_id)
        backend = "SQLite" if args.sqlite else "PostgreSQL"
        print(
            f"\n{N_WINDOWS} windows, {N_WINDOWS * 15 * N_BINS} accumulator rows, {backend}, "
            f"1-minute load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
        )
        print(f"{'what':<62} {'median ms':>10} {'p95 ms':>8}")
        for label, values in [
            ("GET damage-index (stored DI), one server process", stored),
            ("  the same, the last window rewritten before each request", one_new),
            ("  the same, every window rewritten before each request", all_new),
            ("HTTP floor: GET /healthz", floor),
            ("baseline activation, wall", walls),
            ("baseline activation, CPU (this process + server backend)", cpus),
            ("baseline activation, CPU of the whole machine", machine),
        ]:
            p95 = float(np.percentile(values, 95))
            print(f"{label:<62} {statistics.median(values):>10.1f} {p95:>8.1f}")
        print(f"{'GET damage-index, CPU per request (server process + backends)':<62} {get_cpu_ms:>10.1f}")
        if n_kept:
            bound = views.WINDOW_VIEWS.max_windows
            print(
                f"window view cache: {view_bytes:,.0f} bytes a window kept ({n_kept} kept), "
                f"{view_bytes * bound / 1e6:.0f} MB at its bound of {bound:,} windows"
            )
        print(
            f"targets: damage-index median under {TARGET_MS:.0f} ms; activation under "
            f"{TARGET_ACTIVATION_MS:.0f} ms"
        )
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=10)
        engine.dispose()
        drop()


if __name__ == "__main__":
    main()
