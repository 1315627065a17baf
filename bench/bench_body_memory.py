"""Server memory and CPU per large body: accepted and refused 16 MiB passages, a 64 MiB batch.

For each case a fresh ``shm serve --no-worker`` process (SQLite, a copy of one migrated file)
is warmed up (a bridge and one small passage), then sent ONE body; the figures are

* extra peak RSS: VmHWM after the request minus VmRSS before it (/proc/<pid>/status), MiB,
  and as a multiple of the body size;
* server CPU for the request (utime + stime from /proc/<pid>/stat), s;
* the slowest ``GET /healthz`` while the request ran (polled every 50 ms), s.

The same cases run against the code before issue 7 (``--baseline-rev``, checked out into a
temporary git worktree) in the same run, beside the targets: a refused 16 MiB passage under
64 MiB extra, an accepted one under 4x its size.

Run: ``.venv/bin/python bench/bench_body_memory.py [--baseline-rev REV]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx
import orjson
from shm_server import ROOT, ShmServer

from app.db.migrate import upgrade_to_head
from tests.synthetic import bridge_body, passage_body

MIB = 1024 * 1024
MEASURED_AT = "2026-12-01T08:15:02.120Z"
#: Samples per trace of the "16 MiB" passage: 15 traces at 15 decimals fill 15.3 MiB.
BIG_SAMPLES = 58_000
TARGET_REFUSED_MIB = 64.0
TARGET_ACCEPTED_FACTOR = 4.0


@dataclass
class Case:
    name: str
    path: str
    body: bytes
    expected: str


@dataclass
class Figure:
    status: int
    extra_mib: float
    cpu_s: float
    worst_healthz_s: float
    wall_s: float


def big_passage(passage_id: str) -> dict:
    return passage_body(
        passage_id, MEASURED_AT, 20.0, n_samples=BIG_SAMPLES, decimals=15, noise_microstrain=0.2
    )


def build_cases() -> list[Case]:
    accepted = big_passage("big-ok")
    invalid = big_passage("big invalid id")  # a space: refused by the model, after parsing
    too_long = {**big_passage("too-long"), "strain_microstrain": {"A3": [0.123456] * 1_700_000}}
    batch = {"passages": [big_passage(f"batch-{k}") for k in range(4)]}
    return [
        Case(
            "refused: one trace of 1.7 M samples", "/v1/bridges/1/passages", orjson.dumps(too_long), "413/422"
        ),
        Case("refused: valid size, bad passage_id", "/v1/bridges/1/passages", orjson.dumps(invalid), "422"),
        Case("accepted: 15 x 58,000 samples", "/v1/bridges/1/passages", orjson.dumps(accepted), "202"),
        Case("accepted batch: 4 such passages", "/v1/bridges/1/passages/batch", orjson.dumps(batch), "200"),
    ]


def measure(database_file: Path, case: Case, cwd: Path, tmp: Path) -> Figure:
    db = tmp / f"case-{time.monotonic_ns()}.sqlite3"
    shutil.copyfile(database_file, db)
    server = ShmServer(f"sqlite:///{db}", worker=False, cwd=cwd)
    try:
        with httpx.Client(base_url=server.base_url, timeout=300) as client:
            assert client.post("/v1/bridges", json=bridge_body()).status_code == 201
            warm = passage_body("warm", MEASURED_AT, 20.0, n_samples=300)
            assert client.post("/v1/bridges/1/passages", json=warm).status_code == 202
        time.sleep(0.5)
        rss_before_kib = server.status_kib("VmRSS")
        cpu_before_s = server.cpu_s()
        worst = [0.0]
        done = threading.Event()

        def probe() -> None:
            with httpx.Client(base_url=server.base_url, timeout=60) as prober:
                while not done.is_set():
                    started = time.monotonic()
                    prober.get("/healthz")
                    worst[0] = max(worst[0], time.monotonic() - started)
                    done.wait(0.05)

        prober = threading.Thread(target=probe)
        prober.start()
        started = time.monotonic()
        with httpx.Client(base_url=server.base_url, timeout=300) as client:
            status = client.post(case.path, content=case.body, headers={"content-type": "application/json"})
        wall_s = time.monotonic() - started
        done.set()
        prober.join()
        return Figure(
            status=status.status_code,
            extra_mib=(server.status_kib("VmHWM") - rss_before_kib) / 1024,
            cpu_s=server.cpu_s() - cpu_before_s,
            worst_healthz_s=worst[0],
            wall_s=wall_s,
        )
    finally:
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--baseline-rev",
        default=None,
        help="also measure this git revision (e.g. 4750a65, before issue 7); it must accept the "
        "current schema, which revisions before migration 0010 do not",
    )
    args = parser.parse_args()
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1/5/15 min)")
    cases = build_cases()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        database_file = tmp / "template.sqlite3"
        upgrade_to_head(f"sqlite:///{database_file}")
        trees = [("now", ROOT)]
        baseline_tree = tmp / "baseline"
        if args.baseline_rev:
            subprocess.run(
                ["git", "worktree", "add", "--detach", "-q", str(baseline_tree), args.baseline_rev],
                cwd=ROOT,
                check=True,
            )
            trees.append((f"before ({args.baseline_rev})", baseline_tree))
        try:
            print(
                f"{'case':40s} {'body MiB':>8s} {'code':12s} {'status':>6s} {'extra MiB':>9s} "
                f"{'x body':>6s} {'CPU s':>6s} {'wall s':>6s} {'healthz s':>9s}"
            )
            for case in cases:
                size_mib = len(case.body) / MIB
                for label, tree in trees:
                    figure = measure(database_file, case, tree, tmp)
                    print(
                        f"{case.name:40s} {size_mib:8.1f} {label:12s} {figure.status:6d} {figure.extra_mib:9.1f} "
                        f"{figure.extra_mib / size_mib:6.2f} {figure.cpu_s:6.2f} {figure.wall_s:6.2f} "
                        f"{figure.worst_healthz_s:9.3f}",
                        flush=True,
                    )
        finally:
            if args.baseline_rev:
                subprocess.run(
                    ["git", "worktree", "remove", "--force", str(baseline_tree)], cwd=ROOT, check=False
                )
    print(
        f"targets: a refused 16 MiB passage under {TARGET_REFUSED_MIB:.0f} MiB extra; "
        f"an accepted one under {TARGET_ACCEPTED_FACTOR:.0f}x its size"
    )


if __name__ == "__main__":
    main()
