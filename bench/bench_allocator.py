"""The allocator settings of `app.allocator` against glibc's defaults, in the same run.

Each side runs in a fresh child process (malloc settings cannot be taken back), twice, the
sides alternating, and prints per call:

* ``encode_traces`` of a 15 x 2,000 passage (the ingestion's trace encoder);
* the worker's analysis step (`app.worker.processing.analyse_one`: decode the stored row, DAF,
  bin, class and f1) on one claimed passage, as `bench/bench_f1.py` times it;
* the ingestion floor of `bench/bench_ingest.py` (parse, validate, encode, insert and commit
  on PostgreSQL, CPU ms per passage), when PostgreSQL answers.

Run: ``.venv/bin/python bench/bench_allocator.py``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

SIDES = ("glibc defaults", "keep_freed_memory")
ROUNDS = 2


def measure(tuned: bool) -> dict[str, float]:
    """This process's figures, after applying the settings if `tuned`."""
    from app.allocator import keep_freed_memory

    if tuned and not keep_freed_memory():
        raise SystemExit("mallopt is unavailable here (not glibc)")
    import numpy as np
    from bench_f1 import NOISE_FRACTION, RATE_HZ, SPEED_M_S, TAIL_S, median_ms, worker_step_ms

    from app.analysis.f1 import tail_start_index
    from app.db import trace_codec
    from tests.synthetic import PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M, synthetic_passage

    start = tail_start_index(RATE_HZ, SPEED_M_S, PAPER_TRUCK_AXLE_SPACINGS_M, SPAN_M)
    passage = synthetic_passage(SPEED_M_S, n_samples=start + int(TAIL_S * RATE_HZ), f1_hz=4.2401)
    peak = np.abs(passage.static_microstrain).max(axis=1, keepdims=True)
    noise = np.random.default_rng(1).normal(size=passage.total_microstrain.shape) * NOISE_FRACTION * peak
    strain = (passage.total_microstrain + noise).astype(np.float32)
    crossing = np.ascontiguousarray(strain[:, :2000])

    figures = {"encode_traces 15 x 2,000": median_ms(lambda: trace_codec.encode_traces(crossing), 1000)}
    with_f1, without_f1, *_ = worker_step_ms(strain)
    figures["worker analyse_one (with f1)"] = with_f1
    figures["worker analyse_one (f1 a no-op)"] = without_f1
    floor = ingestion_floor_cpu_ms()
    if floor is not None:
        figures["ingestion floor, CPU (PostgreSQL)"] = floor
    return figures


def ingestion_floor_cpu_ms() -> float | None:
    import bench_ingest
    from pg_scratch import create_database, drop_database

    try:
        name, url = create_database("shm_bench_allocator")
    except Exception:
        return None
    try:
        return bench_ingest.floor_cpu_ms(url, 200, "allocator").cpu_ms
    finally:
        drop_database(name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", choices=("default", "tuned"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child == "tuned")))
        return

    print(
        f"allocator settings vs glibc defaults; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}"
    )
    runs: dict[str, list[dict[str, float]]] = {side: [] for side in SIDES}
    for _ in range(ROUNDS):
        for side, child in zip(SIDES, ("default", "tuned"), strict=True):
            output = subprocess.run(
                [sys.executable, __file__, "--child", child],
                check=True,
                capture_output=True,
                text=True,
                cwd=ROOT,
            ).stdout
            runs[side].append(json.loads(output.strip().splitlines()[-1]))
    names = list(runs[SIDES[0]][0])
    print(
        f"{'ms per call (median; best of ' + str(ROUNDS) + ' runs)':<42}{SIDES[0]:>18}{SIDES[1]:>20}{'ratio':>8}"
    )
    for name in names:
        default, tuned = (min(run[name] for run in runs[side]) for side in SIDES)
        print(f"{name:<42}{default:>18.3f}{tuned:>20.3f}{tuned / default:>8.2f}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
