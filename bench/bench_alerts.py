"""Alerting costs: evaluation's share of the worker's time, and crossing-to-webhook latency.

1. Worker time per passage into PostgreSQL, with and without alert evaluation, in the same
   run and on the same data: N passages of 15 sensors x 2,000 samples, an active baseline,
   three enabled rules on the bridge (one low enough to fire). "Without" replaces the
   evaluation step of ``recompute_windows`` (where every window update calls it, in the same
   transaction) by a no-op. Runs alternate (without, with, without, ...) so the machine's
   load drifts alike over both (which goes first alternates too); the median of each is compared. Also: batches alternating
   with and without evaluation inside one drain (paired in time; the mean of the pairs'
   differences), and the time spent inside the evaluation timed directly. Target: under 5 % more.
2. Latency from the window update that crosses a threshold (the start of its transaction)
   to the webhook's arrival at a loopback receiver, over >= 100 crossings (firing and
   resolved alternately), the delivery loop running in a thread at the default poll
   interval, on PostgreSQL and on SQLite. Target: p99 under 2 s.

Run: .venv/bin/python bench/bench_alerts.py [--passages 800] [--crossings 120] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime, timedelta
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# One BLAS thread, as the service's processes run (app/__init__.py sets it; numpy reads it when
# it loads its BLAS, so before numpy is imported).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np
from pg_scratch import create_database, drop_database
from sqlalchemy import update

from app.alerts import manage
from app.alerts.delivery import start_delivery_thread
from app.alerts.evaluation import on_windows_changed, on_windows_recomputed
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.migrate import upgrade_to_head
from app.db.models import (
    AlertEvent,
    AlertRule,
    Bridge,
    DamageWindow,
    Passage,
    PassageDaf,
    WebhookAttempt,
    WebhookDelivery,
    WindowAccumulator,
)
from app.services.baselines import create_baseline
from app.worker.loop import Worker
from tests.factories import make_bridge, make_passage

OVERHEAD_TARGET_PERCENT = 5.0
LATENCY_TARGET_P99_S = 2.0
N_SAMPLES = 2000
T0 = datetime(2026, 1, 1, tzinfo=UTC)


def load(factory, n: int) -> int:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, min_passages_per_bin=2)
        for i in range(n):
            make_passage(
                session,
                bridge,
                f"p-{i}",
                T0 + timedelta(days=30) * i / n,
                float(rng.uniform(15.0, 18.0)),  # ten 0.3 m/s bins: a DI in every window
                n_samples=N_SAMPLES,
                dynamic_phase_rad=float(rng.uniform(0, 6.28)),
                damage=0.5 if i > 0.8 * n else 0.0,
            )
        return bridge.id


def reset(factory) -> None:  # type: ignore[no-untyped-def]
    """Back to a full queue and rules in state normal (the baseline stays active)."""
    with unit_of_work(factory) as session:
        for table in (
            WebhookAttempt,
            WebhookDelivery,
            AlertEvent,
            PassageDaf,
            WindowAccumulator,
            DamageWindow,
        ):
            session.execute(table.__table__.delete())  # type: ignore[attr-defined]
        session.execute(
            update(Passage).values(status="queued", attempts=0, claim_token=None, lease_expires_at=None)
        )
        session.execute(update(AlertRule).values(state="normal"))


def _install(hook) -> None:  # type: ignore[no-untyped-def]
    """Make ``hook(session, bridge_id, window_starts, now)`` the evaluation step that
    `app.services.damage_index.recompute_windows` runs after storing windows."""
    import app.services.damage_index as damage_index

    damage_index.on_windows_changed = hook  # type: ignore[attr-defined]


def _uninstall() -> None:
    import app.services.damage_index as damage_index

    damage_index.on_windows_changed = on_windows_recomputed  # type: ignore[attr-defined]


#: Largest claim of the timed drains: 25 fixes every batch at 25 passages; the worker's default
#: (100) lets claims grow after full ones, as they do when the queue is deep (--max-batch-size).
MAX_BATCH = [25]


def timed_drain(factory, url: str, n: int, evaluate: bool) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """(ms of worker time per passage, ms of it inside on_windows_changed per passage)."""
    reset(factory)
    inside = [0.0]

    def timed_evaluation(session, bridge_id, starts, now):  # type: ignore[no-untyped-def]
        # The window rows' flush happens at commit without evaluation too: not counted.
        session.flush()
        started = time.perf_counter()
        events = on_windows_recomputed(session, bridge_id, starts, now)
        inside[0] += time.perf_counter() - started
        return events

    _install(timed_evaluation if evaluate else (lambda session, bridge_id, starts, now: []))
    try:
        settings = Settings(database_url=url, worker_batch_size=25, worker_max_batch_size=MAX_BATCH[0])
        worker = Worker(factory, settings)
        started = time.perf_counter()
        assert worker.drain() == n
        return (time.perf_counter() - started) / n * 1e3, inside[0] / n * 1e3
    finally:
        _uninstall()


def paired_batches(factory, url: str, n: int, evaluate_first: bool) -> list[tuple[float, float]]:  # type: ignore[no-untyped-def]
    """(ms without, ms with) of neighbouring full batches of one drain, evaluation on every
    other batch, so that the two of a pair see the same machine load. ``evaluate_first``
    alternates between drains, so each batch of the data gets both treatments (with a
    fixed order, odd and even batches, which hold different windows, would differ anyway)."""
    reset(factory)
    evaluate = [evaluate_first]

    def maybe_evaluate(session, bridge_id, starts, now):  # type: ignore[no-untyped-def]
        return on_windows_recomputed(session, bridge_id, starts, now) if evaluate[0] else []

    _install(maybe_evaluate)
    times: list[tuple[bool, float]] = []
    try:
        worker = Worker(factory, Settings(database_url=url, worker_batch_size=25, worker_max_batch_size=25))
        while True:
            started = time.perf_counter()
            outcome = worker.run_once()
            elapsed = time.perf_counter() - started
            if outcome.claimed == 0:
                break
            times.append((evaluate[0], elapsed * 1e3 if outcome.claimed == 25 else math.nan))
            evaluate[0] = not evaluate[0]
    finally:
        _uninstall()
    pairs = []
    for (first_evaluated, first), (_, second) in zip(times[::2], times[1::2], strict=False):
        if not (math.isnan(first) or math.isnan(second)):
            pairs.append((second, first) if first_evaluated else (first, second))
    return pairs


def overhead(n: int, repeats: int) -> None:
    name, url = create_database("shm_bench_alerts")
    engine = build_engine(url)
    factory = session_factory(engine)
    settings = Settings(database_url=url, webhook_allow_loopback=True)
    try:
        print(f"loading {n} passages of 15 x {N_SAMPLES} samples into PostgreSQL ...", flush=True)
        bridge_id = load(factory, n)
        Worker(factory, Settings(database_url=url, worker_batch_size=50)).drain()
        now = datetime.now(UTC)
        with unit_of_work(factory) as session:
            bridge = session.get(Bridge, bridge_id)
            create_baseline(
                session,
                bridge,
                name="day 0-3",
                start=T0,
                end=T0 + timedelta(days=3),
                vehicle_class=None,
                activate=True,
                include_multiple_presence=False,
                now=now,
            )
            endpoint = manage.create_endpoint(session, bridge, "http://127.0.0.1:9/", "", True, settings, now)
            for i, (indicator, group, threshold) in enumerate(
                [("di_percent", None, 40.0), ("di_percent", None, 500.0), ("group_di_percent", "C", 500.0)]
            ):
                manage.create_rule(
                    session,
                    bridge,
                    {
                        "name": f"rule {i}",
                        "indicator": indicator,
                        "sensor_group": group,
                        "threshold": threshold,
                        "for_windows": 2,
                        "min_passages": 10,
                        "endpoint_ids": [endpoint.id],
                    },
                    now,
                )
        without, with_, inside = [], [], []
        for i in range(repeats):
            # Which goes first alternates, so neither always runs on the other's leftovers.
            for evaluate in (False, True) if i % 2 == 0 else (True, False):
                total_ms, evaluation_ms = timed_drain(factory, url, n, evaluate=evaluate)
                if evaluate:
                    with_.append(total_ms)
                    inside.append(evaluation_ms / total_ms * 100.0)
                else:
                    without.append(total_ms)
        pairs = [pair for i in range(repeats) for pair in paired_batches(factory, url, n, i % 2 == 1)]
        with unit_of_work(factory, read_only=True) as session:
            fired = session.query(AlertEvent).filter(AlertEvent.to_state == "firing").count()
        base, alerted = statistics.median(without), statistics.median(with_)
        extra = (alerted / base - 1.0) * 100.0
        batches = "of 25" if MAX_BATCH[0] == 25 else f"from 25 growing to {MAX_BATCH[0]}"
        print(f"\nworker time per passage, PostgreSQL, batches {batches}, {n} passages, median of {repeats}:")
        print(
            f"  without alert evaluation (baseline)   {base:7.3f} ms   runs {[round(x, 3) for x in without]}"
        )
        print(
            f"  with 3 rules evaluated                {alerted:7.3f} ms   runs {[round(x, 3) for x in with_]}"
        )
        extra_min = (min(with_) / min(without) - 1.0) * 100.0
        print(f"  evaluation adds {extra_min:+.2f} % by the fastest runs (least disturbed by the load)")
        verdict = "meets" if extra < OVERHEAD_TARGET_PERCENT else "MISSES"
        print(
            f"  evaluation adds {extra:+.2f} % by the medians (target < {OVERHEAD_TARGET_PERCENT:.0f} %: {verdict})"
        )
        share = statistics.median(inside)
        verdict = "meets" if share < OVERHEAD_TARGET_PERCENT else "MISSES"
        print(
            f"  time inside on_windows_changed, timed directly: {share:.2f} % of the worker's time "
            f"(runs {[round(x, 2) for x in inside]}; target < {OVERHEAD_TARGET_PERCENT:.0f} %: {verdict})"
        )
        # The mean of the pairs' differences over the mean batch without: the cost per passage.
        # (The median would hide the cost of the few batches that write a transition; it is
        # shown beside, as the typical batch's cost.)
        without_ms = statistics.mean(b for b, _ in pairs)
        pair_extra = statistics.mean(w - b for b, w in pairs) / without_ms * 100
        typical = statistics.median(w - b for b, w in pairs) / statistics.median(b for b, _ in pairs) * 100
        verdict = "meets" if pair_extra < OVERHEAD_TARGET_PERCENT else "MISSES"
        print(
            f"  paired batches of 25 (evaluation on every other batch of one drain, {len(pairs)} pairs): mean "
            f"batch {without_ms:.1f} ms without; evaluation adds {pair_extra:+.2f} % by the mean "
            f"difference (target < {OVERHEAD_TARGET_PERCENT:.0f} %: {verdict}), {typical:+.2f} % by the median"
        )
        print(f"  firing events written in the last run: {fired}")
    finally:
        engine.dispose()
        drop_database(name)


class Arrivals:
    def __init__(self) -> None:
        self.at: dict[int, float] = {}
        self.lock = threading.Lock()

    def serve(self) -> ThreadingHTTPServer:
        arrivals = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("content-length", "0")))
                arrived = time.perf_counter()
                event_id = json.loads(body)["data"]["event_id"]
                with arrivals.lock:
                    arrivals.at.setdefault(event_id, arrived)
                self.send_response(204)
                self.send_header("content-length", "0")
                self.end_headers()

        server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        server.daemon_threads = True
        threading.Thread(target=server.serve_forever, daemon=True).start()
        return server


def latency(url: str, label: str, crossings: int) -> None:
    engine = build_engine(url)
    factory = session_factory(engine)
    settings = Settings(database_url=url, webhook_allow_loopback=True)  # default poll interval
    arrivals = Arrivals()
    server = arrivals.serve()
    receiver_url = f"http://127.0.0.1:{server.server_address[1]}/hook"
    now = datetime.now(UTC)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, name=f"latency {label}")
        endpoint = manage.create_endpoint(session, bridge, receiver_url, "", True, settings, now)
        manage.create_rule(
            session,
            bridge,
            {
                "name": "r",
                "indicator": "di_percent",
                "threshold": 10.0,
                "clear_threshold": 5.0,
                "endpoint_ids": [endpoint.id],
            },
            now,
        )
        session.add(
            DamageWindow(
                bridge_id=bridge.id,
                window_start=T0,
                window_end=T0 + timedelta(days=1),
                n_passages=30,
                coverage=1.0,
                di_percent=1.0,
                di_by_group_percent={},
                updated_at=now,
            )
        )
        bridge_id = bridge.id
    thread, stop = start_delivery_thread(factory, settings)
    rng = random.Random(0)
    started_at: dict[int, float] = {}
    try:
        for i in range(crossings):
            time.sleep(rng.uniform(0.05, 0.4))
            t0 = time.perf_counter()
            with unit_of_work(factory) as session:
                window = session.get(DamageWindow, (bridge_id, T0))
                window.di_percent = 20.0 if i % 2 == 0 else 1.0  # over the trigger, then under clear
                window.updated_at = datetime.now(UTC)
                (event,) = on_windows_changed(
                    session, session.get(Bridge, bridge_id), [window], datetime.now(UTC)
                )
                event_id = event.id
            started_at[event_id] = t0
        deadline = time.monotonic() + 30
        while len(arrivals.at) < crossings and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(timeout=10)
        server.shutdown()
        engine.dispose()
    lost = set(started_at) - set(arrivals.at)
    delays = sorted(arrivals.at[e] - started_at[e] for e in started_at if e in arrivals.at)
    p50 = statistics.median(delays)
    p99 = float(np.percentile(delays, 99))
    verdict = "meets" if p99 < LATENCY_TARGET_P99_S and not lost else "MISSES"
    print(
        f"  {label:10s} {len(delays)} crossings: p50 {p50 * 1e3:6.0f} ms  p99 {p99 * 1e3:6.0f} ms  "
        f"max {delays[-1] * 1e3:6.0f} ms  lost {len(lost)}  (target p99 < {LATENCY_TARGET_P99_S:.0f} s, "
        f"poll {settings.webhook_poll_interval_s} s: {verdict})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passages", type=int, default=800)
    parser.add_argument("--crossings", type=int, default=120)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--max-batch-size",
        type=int,
        default=25,
        help="largest claim of the timed drains (25: fixed batches; 100: the worker's default growth)",
    )
    args = parser.parse_args()
    MAX_BATCH[0] = args.max_batch_size
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1/5/15 min)")
    overhead(args.passages, args.repeats)
    print("\nthreshold crossing (start of the window update's transaction) to webhook arrival:")
    name, url = create_database("shm_bench_alerts")
    try:
        latency(url, "PostgreSQL", args.crossings)
    finally:
        drop_database(name)
    with tempfile.TemporaryDirectory() as tmp:
        sqlite_url = f"sqlite:///{tmp}/bench.sqlite3"
        upgrade_to_head(sqlite_url)
        latency(sqlite_url, "SQLite", args.crossings)
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1/5/15 min)")


if __name__ == "__main__":
    main()
