"""Server render time of each dashboard page, for a bridge with a year of daily windows and 10^5 passages.

Seeds a scratch PostgreSQL database (bench/pg_scratch.py) with bulk SQL: one bridge with 15
sensors, an active baseline (15 x 40 cells), 365 daily windows with their accumulators
(15 sensors x 40 bins each, 219,000 rows) and stored DI, and 100,000 passages over the year
(a few queued and rejected), one of them with its raw traces and DAFs, and 4 alert rules with
1,460 alert events (a firing and a resolution per rule every few days: far more than a bridge
sees, so the markers and the events table are measured at their worst), seeded after a first
round that times the list and bridge pages without them (the baseline). Then renders every page
through the ASGI app in-process (Starlette's TestClient: no network, no server process) and
prints p50/p95 per page beside the 300 ms target; ``GET /healthz`` is the floor of the same path.
Run: .venv/bin/python bench/bench_dashboard.py [--requests N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from fastapi.testclient import TestClient
from pg_scratch import create_database, drop_database
from sqlalchemy import insert, text

from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import (
    AlertEvent,
    AlertRule,
    DamageWindow,
    PassageDaf,
    PassageTrace,
    WindowAccumulator,
)
from app.db.repositories.passages import trace_columns
from app.main import create_app
from app.services.damage_index import refresh_windows
from tests.factories import add_active_baseline, make_bridge
from tests.synthetic import synthetic_passage

TARGET_MS = 300.0
N_WINDOWS = 365
N_BINS = 40
N_PASSAGES = 100_000
N_RULES = 4
N_ALERT_EVENTS = 1460

_PASSAGES_SQL = text("""
    INSERT INTO passages (
        bridge_id, vendor_passage_id, body_sha256, measured_at, received_at, speed_m_s,
        axle_weights_kn, axle_spacings_m, sampling_rate_hz, n_samples, missing_sensors,
        temperature_c, lane, multiple_presence, status, attempts, processed_at,
        velocity_bin, vehicle_class, window_start, filter_span_samples)
    SELECT :bridge_id, 'bench-' || g, md5(g::text) || md5((g + 1)::text),
        :t0 + g * (:step_s * interval '1 second'),
        :t0 + g * (:step_s * interval '1 second') + interval '2 seconds',
        15 + 3 * random(),
        CAST('[49.9, 108.8, 78.0, 78.0, 78.0]' AS json), CAST('[3.6, 6.1, 1.3, 1.3]' AS json),
        1000, 2050, CAST('[]' AS json), 11.5, 1, false,
        CASE WHEN g % 997 = 0 THEN 'rejected' WHEN g > :n - 40 THEN 'queued' ELSE 'processed' END,
        1, :t0 + g * (:step_s * interval '1 second') + interval '5 seconds',
        50 + (g % 10), '1+1+3', date_trunc('day', :t0 + g * (:step_s * interval '1 second')), 235
    FROM generate_series(1, :n) AS g
""")


def first_day(now: datetime) -> datetime:
    return (now - timedelta(days=N_WINDOWS)).replace(hour=0, minute=0, second=0, microsecond=0)


def seed(factory, now: datetime) -> tuple[int, int, int]:  # type: ignore[no-untyped-def]
    """(bridge id, baseline id, id of the passage with traces)."""
    rng = np.random.default_rng(0)
    t0 = first_day(now)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, "Bench bridge", min_passages_per_bin=3)
        baseline = add_active_baseline(
            session, bridge, t0, lambda b: 1.1 + 0.05 * np.sin(b / 3), n_bins=N_BINS
        )
        windows, cells = [], []
        for day in range(N_WINDOWS):
            start = t0 + timedelta(days=day)
            windows.append(
                {
                    "bridge_id": bridge.id,
                    "window_start": start,
                    "window_end": start + timedelta(days=1),
                    "n_passages": N_PASSAGES // N_WINDOWS,
                    "di_by_group_percent": {},
                    "n_bins": 0,
                    "n_cells": 0,
                    "updated_at": now,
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
                    for b, (n, m) in enumerate(zip(counts, means, strict=True))
                ]
        session.execute(insert(DamageWindow), windows)
        session.execute(insert(WindowAccumulator), cells)
        session.flush()
        refresh_windows(session, bridge, None, now)
        step_s = (now - t0).total_seconds() / (N_PASSAGES + 1)
        session.execute(_PASSAGES_SQL, {"bridge_id": bridge.id, "t0": t0, "step_s": step_s, "n": N_PASSAGES})
        passage_id = int(
            session.execute(
                text(
                    "SELECT id FROM passages WHERE bridge_id = :b AND status = 'processed' ORDER BY id DESC LIMIT 1"
                ),
                {"b": bridge.id},
            ).scalar_one()
        )
        record = synthetic_passage(16.0)
        session.add(
            PassageTrace(
                passage_id=passage_id,
                sensor_codes=list(record.sensor_codes),
                **trace_columns(record.total_microstrain),
            )
        )
        session.execute(
            text("UPDATE passages SET n_samples = :n WHERE id = :id"),
            {"n": record.total_microstrain.shape[1], "id": passage_id},
        )
        session.execute(
            insert(PassageDaf),
            [{"passage_id": passage_id, "sensor_id": s.id, "daf": 1.08} for s in bridge.sensors],
        )
        session.execute(text("ANALYZE"))
        return bridge.id, baseline.id, passage_id


def seed_alerts(session, bridge_id: int, t0: datetime, now: datetime) -> None:  # type: ignore[no-untyped-def]
    """N_RULES rules, and N_ALERT_EVENTS events alternating firing / resolved across the year."""
    indicators = ["di_percent", "damage_score", "group_di_percent", "di_percent"]
    rules = []
    for i in range(N_RULES):
        rule = AlertRule(
            bridge_id=bridge_id,
            name=f"rule {i}",
            enabled=True,
            indicator=indicators[i % len(indicators)],
            sensor_group="B" if indicators[i % len(indicators)] == "group_di_percent" else None,
            threshold_auto=False,
            trigger_threshold=10.0 + i,
            for_windows=1 + i,
            min_coverage=0.0,
            min_passages=1,
            no_data_after_s=3600,
            max_rejected_share=0.2,
            rejected_lookback_s=3600,
            endpoint_ids=[],
            state="firing" if i % 2 else "normal",
            state_since=now,
            created_at=now,
            updated_at=now,
        )
        session.add(rule)
        rules.append(rule)
    session.flush()
    events = []
    for k in range(N_ALERT_EVENTS):
        rule = rules[k % N_RULES]
        day = (k // N_RULES) % N_WINDOWS
        firing = (k // N_RULES) % 2 == 0
        start = t0 + timedelta(days=day)
        events.append(
            {
                "bridge_id": bridge_id,
                "rule_id": rule.id,
                "from_state": "normal" if firing else "firing",
                "to_state": "firing" if firing else "resolved",
                "occurred_at": start + timedelta(days=1, minutes=5),
                "indicator": rule.indicator,
                "value": 12.0 if firing else 8.0,
                "threshold": rule.trigger_threshold,
                "window_start": start,
                "window_end": start + timedelta(days=1),
                "details": {},
                "notified": True,
            }
        )
    session.execute(insert(AlertEvent), events)


def timed(client: TestClient, path: str, n: int) -> list[float]:
    client.get(path).raise_for_status()  # warm up (template compile, statement cache)
    times = []
    for _ in range(n):
        started = time.perf_counter()
        response = client.get(path)
        times.append((time.perf_counter() - started) * 1e3)
        response.raise_for_status()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=30, help="timed requests per page")
    args = parser.parse_args()
    name, url = create_database("shm_bench_dashboard")
    engine = build_engine(url)
    try:
        started = time.perf_counter()
        now = datetime.now(UTC)
        factory = session_factory(engine)
        bridge_id, baseline_id, passage_id = seed(factory, now)
        seed_s = time.perf_counter() - started
        without_alerts = [
            ("bridges list  /", "/"),
            ("bridge page, all 365 windows", f"/bridges/{bridge_id}?range=all"),
            ("bridge page, default (last 30 days)", f"/bridges/{bridge_id}"),
        ]
        pages = [
            ("bridges list  /", "/"),
            ("bridge page, all 365 windows", f"/bridges/{bridge_id}?range=all"),
            ("bridge page, default (last 30 days)", f"/bridges/{bridge_id}"),
            ("passage page (15 traces x 2,050 samples)", f"/passages/{passage_id}"),
            ("baseline page (600 bins)", f"/bridges/{bridge_id}/baselines/{baseline_id}"),
            ("floor: GET /healthz", "/healthz"),
        ]
        with TestClient(create_app(Settings(database_url=url, log_level="WARNING"))) as client:
            baseline = [(label, timed(client, path, args.requests)) for label, path in without_alerts]
            with unit_of_work(factory) as session:
                seed_alerts(session, bridge_id, first_day(now), now)
                session.execute(text("ANALYZE alert_events"))
            html = client.get(f"/bridges/{bridge_id}").text
            assert html.count("<tr><td>") >= 12, "the bridge page lists its windows"
            assert html.count("<tr data-event-id=") == 20, "the bridge page lists its newest events"
            assert html.count("<tr data-rule-id=") == N_RULES, "and its rules"
            results = [(label, timed(client, path, args.requests)) for label, path in pages]
        load = os.getloadavg()
        print(
            f"\ndashboard pages, PostgreSQL, in-process ASGI; {N_WINDOWS} daily windows, "
            f"{N_PASSAGES:,} passages (seeded in {seed_s:.0f} s); load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
        )
        print(f"{'page':<44} {'p50 ms':>8} {'p95 ms':>8} {'target ms':>10}")
        print("baseline: no alert rule or event (the first round)")
        for label, values in baseline:
            print(f"  {label:<42} {statistics.median(values):>8.1f} {float(np.percentile(values, 95)):>8.1f}")
        print(f"with {N_RULES} alert rules and {N_ALERT_EVENTS:,} alert events (markers, rules, events)")
        for label, values in results:
            p95 = float(np.percentile(values, 95))
            target = "" if "floor" in label else f"{TARGET_MS:.0f}"
            print(f"  {label:<42} {statistics.median(values):>8.1f} {p95:>8.1f} {target:>10}")
    finally:
        engine.dispose()
        drop_database(name)


if __name__ == "__main__":
    main()
