"""Wall and CPU time of a selection of the test suite, per checkout, serially and on N processes.

(Not named bench_*: `make bench` does not run it, since it runs the tests.)

    python bench/suite_timing.py [--checkout DIR ...] [--workers 0 2] [-- PYTEST_ARGS ...]

Each checkout (default: this one) runs the same pytest selection with its own sources and the
Python of this checkout's virtual environment, once per ``--workers`` value (0: one process,
without pytest-xdist's scheduling), one after the other, so a baseline checkout and a changed
one are measured in the same run under the same load. Prints, per run: wall time, CPU time of
pytest and every process it waited for (servers, workers, the demo), and the 1-minute load
average before and after. CI=true makes the PostgreSQL tests mandatory (set
SHM_TEST_POSTGRES_URL to a scratch database).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load_1min() -> float:
    return os.getloadavg()[0]


def run_once(checkout: Path, workers: int, pytest_args: list[str]) -> dict[str, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before = _load_1min()
    started = time.monotonic()
    distribution = ["-n", str(workers), "--dist", "loadfile", "--no-loadscope-reorder"] if workers else []
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *distribution, *pytest_args],
        cwd=checkout,
        env=os.environ | {"CI": os.environ.get("CI", "true")},
        capture_output=True,
        text=True,
    )
    wall_s = time.monotonic() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr[-300:]
    print(f"    {summary}")
    return {
        "wall_s": wall_s,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "load_before": load_before,
        "load_after": _load_1min(),
        "returncode": float(done.returncode),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkout", action="append", type=Path, help="repository checkout (repeatable)")
    parser.add_argument("--workers", type=int, nargs="+", default=[0], help="pytest-xdist processes; 0: none")
    parser.add_argument("pytest_args", nargs="*", help="after --: what pytest runs")
    args = parser.parse_args()
    checkouts = args.checkout or [ROOT]
    rows = []
    for checkout in checkouts:
        for workers in args.workers:
            print(f"{checkout} workers={workers}: pytest {' '.join(args.pytest_args)}", flush=True)
            rows.append((checkout, workers, run_once(checkout.resolve(), workers, args.pytest_args)))
    print(
        f"\n{'checkout':40s} {'workers':>7s} {'wall s':>8s} {'CPU s':>8s} {'load before':>11s} {'after':>6s} rc"
    )
    for checkout, workers, r in rows:
        print(
            f"{str(checkout)[-40:]:40s} {workers:7d} {r['wall_s']:8.1f} {r['cpu_s']:8.1f} "
            f"{r['load_before']:11.2f} {r['load_after']:6.2f} {int(r['returncode'])}"
        )
    return 0 if all(r["returncode"] == 0 for _, _, r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
