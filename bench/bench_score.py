"""What the damage score costs: worker CPU per passage with and without it, and a calibration.

Same data as ``bench/bench_worker.py`` (N passages of 15 sensors x 2,000 samples over 30
daily windows, PostgreSQL, an active baseline, so every batch recomputes its windows): one
worker in this process, batches of 25, run alternately with the score on and off
(`app.services.damage_index.SCORE_ENABLED`, a switch for this bench only), median of the
runs. CPU is this process's plus the PostgreSQL backends' serving it (bench_worker's
accounting). Also: the calibration of the baseline (`app.services.baselines.calibrate`:
one query and 1000 pseudo-windows), timed alone. Target: the score adds < 10 % to the
worker's CPU per passage.
Run: .venv/bin/python bench/bench_score.py [--passages 600] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_worker import BATCH, load_with_baseline, run_in_process
from pg_scratch import create_database, drop_database
from sqlalchemy import select

from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import Baseline, Bridge
from app.db.repositories.baselines import baseline_bin_arrays
from app.db.repositories.windows import accumulator_arrays, window_starts_of
from app.services import damage_index
from app.services.baselines import SCORE_PSEUDO_WINDOWS, calibrate

TARGET_OVERHEAD = 0.10


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passages", type=int, default=600)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    n = args.passages
    name, url = create_database()
    engine = build_engine(url)
    admin = build_engine(url)
    factory = session_factory(engine)
    try:
        bridge_id = load_with_baseline(
            engine, factory, url, n, baseline_days=10, baseline_name="first 10 days"
        )
        calibration_s = []
        with unit_of_work(factory) as session:
            bridge = session.get(Bridge, bridge_id)
            baseline = session.scalar(select(Baseline))
            assert bridge is not None and baseline is not None
            members = baseline.n_passages
            for _ in range(args.repeat):
                started = time.perf_counter()
                calibrate(session, bridge, baseline)
                calibration_s.append(time.perf_counter() - started)
            per_window = baseline.score_passages_per_window
            session.rollback()

        load_before = os.getloadavg()[0]
        runs: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
        for _ in range(args.repeat):
            for enabled in (False, True):
                damage_index.SCORE_ENABLED = enabled
                runs[enabled].append(run_in_process(engine, admin, name, url, n))
        damage_index.SCORE_ENABLED = True
        load_after = os.getloadavg()[0]
        # The score's own numpy, alone: one window's recompute, as a batch of 25 needs it.
        with unit_of_work(factory, read_only=True) as session:
            bridge = session.get(Bridge, bridge_id)
            assert bridge is not None
            layout = damage_index.SensorLayout.of(bridge)
            rules = damage_index.DiRules(
                bridge.min_passages_per_bin, bridge.min_dynamic_increment, bridge.window_s
            )
            bins = baseline_bin_arrays(session, bridge.active_baseline_id or 0)
            assert bins is not None
            starts = window_starts_of(session, bridge_id)[5:6]
            cells = damage_index.window_cells(
                layout, starts, accumulator_arrays(session, bridge_id, bins.vehicle_class, starts)
            )
        calls = 300
        cpu = time.process_time()
        for _ in range(calls):
            damage_index.compute_scores(layout, rules, bins, cells)
        score_call_s = (time.process_time() - cpu) / calls
        cpu = time.process_time()
        for _ in range(calls):
            damage_index.compute_windows(layout, rules, bins, cells)
        di_call_s = (time.process_time() - cpu) / calls
        without = statistics.median(r[1] for r in runs[False])
        with_score = statistics.median(r[1] for r in runs[True])
        overhead = with_score / without - 1.0
        print(
            f"\nworker, {n} passages, batches of {BATCH}, PostgreSQL; 1-minute load "
            f"{load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} cores (median of {args.repeat})"
        )
        print(f"{'configuration':<40} {'passages/s':>10} {'CPU ms/passage':>15}")
        for label, enabled in (("without the score (baseline)", False), ("with the score", True)):
            rate = statistics.median(r[0] for r in runs[enabled])
            cpu = statistics.median(r[1] for r in runs[enabled])
            print(f"{label:<40} {rate:>10.0f} {cpu * 1e3:>15.3f}")
        verdict = "meets" if overhead < TARGET_OVERHEAD else "MISSES"
        print(f"score overhead: {overhead * 100:+.1f} % of CPU per passage ({verdict} < 10 %)")
        print(
            f"one window's recompute, CPU: score {score_call_s * 1e6:.0f} us, DI {di_call_s * 1e6:.0f} us; "
            f"the score per passage at one window per batch of {BATCH}: {score_call_s / BATCH * 1e6:.1f} us "
            f"({score_call_s / BATCH / without * 100:.1f} % of the worker's CPU per passage)"
        )
        print(
            f"calibration of a {members}-passage baseline ({per_window} per pseudo-window, {SCORE_PSEUDO_WINDOWS} "
            f"pseudo-windows): median {statistics.median(calibration_s) * 1e3:.0f} ms"
        )
    finally:
        engine.dispose()
        admin.dispose()
        drop_database(name)


if __name__ == "__main__":
    main()
