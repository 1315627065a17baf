"""Worker throughput and CPU per passage into PostgreSQL, against the cost of the work itself.

Loads N passages of 15 sensors x 2,000 samples (over 30 daily windows) into a fresh
PostgreSQL database with an active baseline, so that every batch recomputes its
windows' DI, then measures, in one run:

* one worker in this process, batches of 25: passages/s and CPU per passage;
* two worker processes at once (this machine has two cores): passages/s, CPU per passage;
  and the same with the service's default batching, where a full claim doubles the next one
  (25 up to ``worker_max_batch_size``, 100) while the queue is deep;
* the floor: the analysis alone (MAF + DAF + bin + class) plus a raw-SQL write of the
  same rows (status, DAF rows, accumulator upsert, window counts; psycopg, one array
  statement each, batches of 25, no locks, no DI), CPU per passage;
* the same single worker again with 49,000 more processed passages stored (seeded by
  bulk SQL into the same windows), for the cost's growth with stored data;
* the single worker and the analysis alone with the bridge's pre-filter set
  (``--prefilter-cutoff-hz``, default 10 Hz, the study's choice) beside the same without it,
  for the cost of the zero-phase low-pass (issue 8 sets it no target).

CPU is this process's (or the worker processes') plus the PostgreSQL backends' serving
them (read from /proc; the server runs on this machine), so it does not depend on how
loaded the machine is as much as wall time does. Targets: >= 1,000 passages/s with two
processes; worker CPU per passage <= 3x the floor; flat from 1k to 50k stored passages.
Run: .venv/bin/python bench/bench_worker.py [--passages 1000] [--stored 50000]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# One BLAS thread, as the service's processes run (app/__init__.py sets it; numpy reads it when
# it loads its BLAS, so before numpy is imported).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np
from pg_scratch import create_database, drop_database
from sqlalchemy import Engine, text

from app.analysis.passage import analyse_passage
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import Bridge, PassageTrace
from app.services.baselines import create_baseline
from app.services.processing import window_cells
from app.worker.loop import Worker
from app.worker.processing import decode_trace
from tests.factories import make_bridge, make_passage

TARGET_PER_S = 1000.0
TARGET_CPU_RATIO = 3.0
BATCH = 25
DEFAULT_MAX_BATCH = Settings.model_fields["worker_max_batch_size"].default
N_SAMPLES = 2000
T0 = datetime(2026, 1, 1, tzinfo=UTC)
CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


# --- CPU of PostgreSQL backends ------------------------------------------------------


def backend_cpu_s(pid: int) -> float:
    """User + system CPU of a server process, s (0 when it is gone or not readable)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S


def backends(admin: Engine, database: str) -> dict[int, float]:
    """CPU so far of every backend connected to ``database`` except the asking one."""
    with admin.connect() as connection:
        pids = connection.execute(
            text("SELECT pid FROM pg_stat_activity WHERE datname = :d AND pid <> pg_backend_pid()"),
            {"d": database},
        ).scalars()
        return {pid: backend_cpu_s(pid) for pid in pids}


def server_cpu_since(admin: Engine, database: str, before: dict[int, float]) -> float:
    now = backends(admin, database)
    return sum(cpu - before.get(pid, 0.0) for pid, cpu in now.items())


# --- data ----------------------------------------------------------------------------


def load(factory, n: int) -> int:  # type: ignore[no-untyped-def]
    """N passages over 30 days (one window a day)."""
    rng = np.random.default_rng(0)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, min_passages_per_bin=3)
        for i in range(n):
            make_passage(
                session,
                bridge,
                f"p-{i}",
                T0 + timedelta(days=30) * i / n,
                float(rng.uniform(12.0, 25.0)),
                n_samples=N_SAMPLES,
                dynamic_phase_rad=float(rng.uniform(0, 6.28)),
            )
        return bridge.id


SNAPSHOT = """
    DROP TABLE IF EXISTS bench_accumulators, bench_windows;
    CREATE TABLE bench_accumulators AS SELECT * FROM window_accumulators;
    CREATE TABLE bench_windows AS SELECT * FROM damage_windows;
"""

RESET = """
    DELETE FROM passage_dafs d USING passages p
        WHERE p.id = d.passage_id AND p.vendor_passage_id NOT LIKE 'seed-%';
    DELETE FROM window_accumulators;
    INSERT INTO window_accumulators SELECT * FROM bench_accumulators;
    DELETE FROM damage_windows;
    INSERT INTO damage_windows SELECT * FROM bench_windows;
    UPDATE passages SET status = 'queued', attempts = 0, claim_token = NULL, lease_expires_at = NULL
        WHERE vendor_passage_id NOT LIKE 'seed-%';
"""


def load_with_baseline(  # type: ignore[no-untyped-def]
    engine: Engine, factory, url: str, n: int, *, baseline_days: int, baseline_name: str
) -> int:
    """Load `n` passages, snapshot them for `reset`, process them once and activate a baseline
    over their first `baseline_days`, so every timed batch recomputes DI and score. The bridge id."""
    print(f"loading {n} passages of 15 x {N_SAMPLES} samples into PostgreSQL ...", flush=True)
    bridge_id = load(factory, n)
    with engine.begin() as connection:
        connection.execute(text(SNAPSHOT))
    Worker(factory, Settings(database_url=url, worker_batch_size=50)).drain()
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        assert bridge is not None
        create_baseline(
            session,
            bridge,
            name=baseline_name,
            start=T0,
            end=T0 + timedelta(days=baseline_days),
            vehicle_class=None,
            activate=True,
            include_multiple_presence=False,
            now=datetime.now(UTC),
        )
    return bridge_id


def reset(engine: Engine) -> None:
    """Back to a full queue of the live passages; stored (seeded) data as it was seeded."""
    with engine.begin() as connection:
        connection.execute(text(RESET))
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
        connection.exec_driver_sql(
            "VACUUM ANALYZE passages, passage_dafs, window_accumulators, damage_windows"
        )


SEED = """
    INSERT INTO passages (bridge_id, vendor_passage_id, body_sha256, measured_at, received_at, speed_m_s,
        axle_weights_kn, axle_spacings_m, sampling_rate_hz, n_samples, missing_sensors, multiple_presence,
        status, attempts, processed_at, velocity_bin, vehicle_class, window_start, filter_span_samples)
    SELECT :bridge_id, 'seed-' || g, md5(g::text), m, m, v, '[]', '[]', 1000, 2000, '[]', false,
        'processed', 1, m, floor(v / 0.3)::int, '1+1+3', date_trunc('day', m), 235
    FROM (SELECT g, TIMESTAMPTZ '2026-01-01 00:00:00+00'
                    + ((g * greatest(2592000 / :n, 1)) % 2592000) * INTERVAL '1 second' AS m,
                 12.0 + 13.0 * random() AS v
          FROM generate_series(1, :n) AS g) AS s;
    INSERT INTO passage_dafs (passage_id, sensor_id, daf)
    SELECT p.id, s.id, 1.1 + 0.05 * sin(p.velocity_bin / 3.0) + 0.01 * (random() - 0.5)
    FROM passages p JOIN sensors s ON s.bridge_id = p.bridge_id WHERE p.vendor_passage_id LIKE 'seed-%';
    INSERT INTO window_accumulators
        (bridge_id, window_start, vehicle_class, sensor_id, velocity_bin, count, sum_daf, sum_sq_daf)
    SELECT p.bridge_id, p.window_start, p.vehicle_class, d.sensor_id, p.velocity_bin,
           count(*), sum(d.daf), sum(d.daf * d.daf)
    FROM passages p JOIN passage_dafs d ON d.passage_id = p.id
    WHERE p.vendor_passage_id LIKE 'seed-%'
    GROUP BY 1, 2, 3, 4, 5;
    INSERT INTO damage_windows (bridge_id, window_start, window_end, n_passages, di_by_group_percent,
        n_bins, n_cells, updated_at)
    SELECT bridge_id, window_start, window_start + INTERVAL '1 day', count(*), '{}', 0, 0, now()
    FROM passages WHERE vendor_passage_id LIKE 'seed-%' GROUP BY 1, 2;
"""


def seed_stored(engine: Engine, bridge_id: int, n: int) -> None:
    """``n`` processed passages (DAF rows, accumulators, window counts) in the live ones' windows."""
    reset(engine)
    with engine.begin() as connection:
        connection.execute(text(SEED.replace(":bridge_id", str(int(bridge_id))).replace(":n", str(int(n)))))
        connection.execute(text(SNAPSHOT))


# --- what is measured ----------------------------------------------------------------


def run_in_process(engine: Engine, admin: Engine, database: str, url: str, n: int) -> tuple[float, float]:
    """One worker in this process: (passages/s, CPU s per passage, client + server)."""
    reset(engine)
    factory = session_factory(engine)
    worker = Worker(factory, Settings(database_url=url, worker_batch_size=BATCH, worker_max_batch_size=BATCH))
    before = backends(admin, database)
    cpu, started = time.process_time(), time.perf_counter()
    processed = worker.drain()
    elapsed, client = time.perf_counter() - started, time.process_time() - cpu
    server = server_cpu_since(admin, database, before)
    assert processed == n, processed
    return n / elapsed, (client + server) / n


def _worker_process(url: str, max_batch: int | None, ready, go, results) -> None:  # type: ignore[no-untyped-def]
    engine = build_engine(url)
    factory = session_factory(engine)
    fixed = {} if max_batch is None else {"worker_max_batch_size": max_batch}
    worker = Worker(factory, Settings(database_url=url, worker_batch_size=BATCH, **fixed))
    with engine.connect() as connection:  # the pool's one connection: the worker reuses it
        pid = connection.scalar(text("SELECT pg_backend_pid()"))
    server_before = backend_cpu_s(pid)
    ready.put(pid)
    go.wait()
    cpu = time.process_time()
    processed = worker.drain()
    client = time.process_time() - cpu
    results.put((processed, client, backend_cpu_s(pid) - server_before, time.perf_counter()))
    engine.dispose()


def run_processes(
    engine: Engine, url: str, n: int, n_workers: int, max_batch: int | None = BATCH
) -> tuple[float, float]:
    """``n_workers`` worker processes started together: (passages/s, CPU s per passage).

    Batches of `BATCH`; ``max_batch=None`` lets them grow as the service's default settings
    do while the queue is deep (`Worker._next_claim_size`)."""
    reset(engine)
    context = mp.get_context("spawn")
    ready, go, results = context.Queue(), context.Event(), context.Queue()
    workers = [
        context.Process(target=_worker_process, args=(url, max_batch, ready, go, results))
        for _ in range(n_workers)
    ]
    for process in workers:
        process.start()
    # Interpreter start-up and imports are not timed: every worker is connected and waiting
    # before the clock starts (they take seconds on a loaded machine).
    for _ in workers:
        ready.get(timeout=300)
    started = time.perf_counter()
    go.set()
    outcomes = [results.get(timeout=600) for _ in workers]
    for process in workers:
        process.join(timeout=60)
    processed = sum(o[0] for o in outcomes)
    assert processed == n, processed
    elapsed = max(o[3] for o in outcomes) - started
    cpu = sum(o[1] + o[2] for o in outcomes)
    return n / elapsed, cpu / n


def set_cutoff(factory, bridge_id: int, cutoff_hz: float | None) -> None:  # type: ignore[no-untyped-def]
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        assert bridge is not None
        bridge.prefilter_cutoff_hz = cutoff_hz


def analysis_cpu_s(records: list, f1_hz: float, bin_m_s: float, cutoff_hz: float | None) -> float:  # type: ignore[type-arg]
    """Median over 5 passes of the analysis CPU s per passage, with or without the pre-filter."""
    spacings = [3.6, 6.1, 1.3, 1.3]
    runs = []
    for _ in range(5):
        cpu = time.process_time()
        for _, _, speed, strain, _ in records:
            analyse_passage(strain, 1000.0, f1_hz, speed, bin_m_s, spacings, prefilter_cutoff_hz=cutoff_hz)
        runs.append((time.process_time() - cpu) / len(records))
    return statistics.median(runs)


def analysed_rows(engine: Engine, bridge_id: int) -> tuple[list, float]:  # type: ignore[type-arg]
    """Every live passage analysed (not timed) and the analysis CPU s per passage (timed)."""
    factory = session_factory(engine)
    with factory() as session:
        bridge = session.get(Bridge, bridge_id)
        assert bridge is not None
        rows = session.execute(
            text(
                "SELECT p.id, p.measured_at, p.speed_m_s, p.n_samples FROM passages p "
                "WHERE p.vendor_passage_id NOT LIKE 'seed-%' ORDER BY p.id"
            )
        ).all()
        traces = {t.passage_id: t for t in session.query(PassageTrace)}
        records = [
            (
                r.id,
                r.measured_at,
                r.speed_m_s,
                decode_trace(traces[r.id], r.n_samples),
                traces[r.id].sensor_codes,
            )
            for r in rows
        ]
        f1_hz, bin_m_s = bridge.f1_hz, bridge.velocity_bin_m_s
    spacings = [3.6, 6.1, 1.3, 1.3]
    cpu = time.process_time()
    results = [
        analyse_passage(strain, 1000.0, f1_hz, speed, bin_m_s, spacings) for _, _, speed, strain, _ in records
    ]
    analysis = (time.process_time() - cpu) / len(records)
    global _RECORDS
    _RECORDS = (records, f1_hz, bin_m_s)
    return list(zip(records, results, strict=True)), analysis


_RECORDS: tuple[list, float, float] = ([], 0.0, 0.0)  # type: ignore[type-arg]


_FLOOR_SQL = [
    """UPDATE passages AS p SET status = 'processed', processed_at = now(), velocity_bin = v.b,
           vehicle_class = v.c, window_start = v.w, filter_span_samples = v.f,
           claim_token = NULL, lease_expires_at = NULL
       FROM unnest(%(id)s::bigint[], %(bin)s::int[], %(cls)s::varchar[], %(ws)s::timestamptz[],
                   %(span)s::int[]) AS v(id, b, c, w, f)
       WHERE p.id = v.id""",
    """INSERT INTO passage_dafs (passage_id, sensor_id, daf)
       SELECT * FROM unnest(%(d_pid)s::bigint[], %(d_sid)s::int[], %(d_daf)s::float8[])""",
    """INSERT INTO window_accumulators
           (bridge_id, window_start, vehicle_class, sensor_id, velocity_bin, count, sum_daf, sum_sq_daf)
       SELECT %(bridge)s, (%(a_ws)s::timestamptz[])[w + 1], (%(a_cls)s::varchar[])[c + 1], s, b, n, t, t2
       FROM unnest(%(a_w)s::int[], %(a_c)s::int[], %(a_s)s::int[], %(a_b)s::int[], %(a_n)s::int[],
                   %(a_t)s::float8[], %(a_t2)s::float8[]) AS v(w, c, s, b, n, t, t2)
       ON CONFLICT (bridge_id, window_start, vehicle_class, sensor_id, velocity_bin) DO UPDATE SET
           count = window_accumulators.count + excluded.count,
           sum_daf = window_accumulators.sum_daf + excluded.sum_daf,
           sum_sq_daf = window_accumulators.sum_sq_daf + excluded.sum_sq_daf""",
    """INSERT INTO damage_windows (bridge_id, window_start, window_end, n_passages, di_by_group_percent,
           n_bins, n_cells, updated_at)
       SELECT %(bridge)s, w, w + INTERVAL '1 day', n, '{}', 0, 0, now()
       FROM unnest(%(w_ws)s::timestamptz[], %(w_n)s::int[]) AS v(w, n)
       ON CONFLICT (bridge_id, window_start) DO UPDATE SET
           n_passages = damage_windows.n_passages + excluded.n_passages""",
]


def raw_write_floor(engine: Engine, admin: Engine, database: str, bridge_id: int, analysed: list) -> float:  # type: ignore[type-arg]
    """CPU s per passage of writing the analysed rows with bare psycopg (client + server)."""
    from app.services.processing import AnalysedPassage
    from app.services.windows import window_bounds

    reset(engine)
    with engine.connect() as connection:
        id_of: dict[str, int] = dict(connection.execute(text("SELECT code, id FROM sensors")).tuples().all())
    batches = []
    for i in range(0, len(analysed), BATCH):
        chunk = []
        for (pid, measured_at, _, _, codes), result in analysed[i : i + BATCH]:
            start, end = window_bounds(measured_at, 86400)
            chunk.append(
                AnalysedPassage(
                    pid, bridge_id, start, end, result.velocity_bin, result.vehicle_class,
                    result.filter_span_samples, np.array([id_of[c] for c in codes]), result.daf, True,
                )
            )  # fmt: skip
        cells = window_cells(chunk)
        windows = sorted({r.window_start for r in chunk})
        batches.append(
            {
                "bridge": bridge_id,
                "id": [r.passage_id for r in chunk],
                "bin": [r.velocity_bin for r in chunk],
                "cls": [r.vehicle_class for r in chunk],
                "ws": [r.window_start for r in chunk],
                "span": [r.filter_span_samples for r in chunk],
                "d_pid": [r.passage_id for r in chunk for _ in r.sensor_ids],
                "d_sid": [int(s) for r in chunk for s in r.sensor_ids],
                "d_daf": [float(d) for r in chunk for d in r.dafs],
                "a_ws": cells.window_starts,
                "a_cls": cells.vehicle_classes,
                "a_w": cells.window_index.tolist(),
                "a_c": cells.class_index.tolist(),
                "a_s": cells.sensor_id.tolist(),
                "a_b": cells.velocity_bin.tolist(),
                "a_n": cells.count.tolist(),
                "a_t": cells.sum_daf.tolist(),
                "a_t2": cells.sum_sq_daf.tolist(),
                "w_ws": windows,
                "w_n": [sum(r.window_start == w for r in chunk) for w in windows],
            }
        )
    raw = engine.raw_connection()
    try:
        pg: Any = raw.driver_connection
        with pg.cursor() as cursor:
            cursor.execute("SELECT pg_backend_pid()")
            pid = cursor.fetchone()[0]
        pg.commit()
        server, cpu = backend_cpu_s(pid), time.process_time()
        for params in batches:
            with pg.cursor() as cursor:
                for sql in _FLOOR_SQL:
                    cursor.execute(sql, params)
            pg.commit()
        client, server = time.process_time() - cpu, backend_cpu_s(pid) - server
    finally:
        raw.close()
    return (client + server) / len(analysed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passages", type=int, default=1000)
    parser.add_argument("--stored", type=int, default=50_000, help="stored passages for the growth check")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each measurement; the median is shown")
    parser.add_argument(
        "--prefilter-cutoff-hz", type=float, default=10.0, help="cut-off for the pre-filter rows, Hz"
    )
    args = parser.parse_args()
    n = args.passages
    name, url = create_database()
    engine = build_engine(url)
    admin = build_engine(url)
    factory = session_factory(engine)
    try:
        bridge_id = load_with_baseline(engine, factory, url, n, baseline_days=3, baseline_name="day 0")

        def median_of(measure):  # type: ignore[no-untyped-def]
            runs = [measure() for _ in range(args.repeat)]
            return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)

        load_before = os.getloadavg()[0]
        one = median_of(lambda: run_in_process(engine, admin, name, url, n))
        set_cutoff(factory, bridge_id, args.prefilter_cutoff_hz)
        one_filtered = median_of(lambda: run_in_process(engine, admin, name, url, n))
        set_cutoff(factory, bridge_id, None)
        two = median_of(lambda: run_processes(engine, url, n, 2))
        two_default = median_of(lambda: run_processes(engine, url, n, 2, max_batch=None))
        analysed, analysis_s = analysed_rows(engine, bridge_id)
        records, f1_hz, bin_m_s = _RECORDS
        analysis_plain_s = analysis_cpu_s(records, f1_hz, bin_m_s, None)
        analysis_filtered_s = analysis_cpu_s(records, f1_hz, bin_m_s, args.prefilter_cutoff_hz)
        write_s = statistics.median(
            raw_write_floor(engine, admin, name, bridge_id, analysed) for _ in range(args.repeat)
        )
        floor_s = analysis_s + write_s
        print(f"seeding {args.stored - n} more processed passages by bulk SQL ...", flush=True)
        seed_stored(engine, bridge_id, args.stored - n)
        big = median_of(lambda: run_in_process(engine, admin, name, url, n))
        load_after = os.getloadavg()[0]

        print(
            f"\nworker, {n} passages, batches of {BATCH}, PostgreSQL 1-minute load {load_before:.1f} -> "
            f"{load_after:.1f} on {os.cpu_count()} cores (median of {args.repeat})"
        )
        print(f"{'configuration':<52} {'passages/s':>10} {'CPU ms/passage':>15} {'x floor':>8}")
        for label, (rate, cpu) in [
            (f"1 worker process, {n} stored passages", one),
            (f"2 worker processes, {n} stored passages", two),
            (f"2 worker processes, default batches ({BATCH} to {DEFAULT_MAX_BATCH})", two_default),
            (f"1 worker process, {args.stored} stored passages", big),
            (f"1 worker process, {n} stored, pre-filter {args.prefilter_cutoff_hz:g} Hz", one_filtered),
        ]:
            print(f"{label:<52} {rate:>10.0f} {cpu * 1e3:>15.3f} {cpu / floor_s:>8.2f}")
        print(
            f"{'floor: analysis + raw-SQL write of the same rows':<52} {'':>10} {floor_s * 1e3:>15.3f} "
            f"{1.0:>8.2f}"
        )
        print(f"{'  of which analysis (MAF + DAF + bin + class)':<52} {'':>10} {analysis_s * 1e3:>15.3f}")
        print(
            f"{'  of which raw-SQL write (psycopg, 4 array statements)':<52} {'':>10} {write_s * 1e3:>15.3f}"
        )
        cutoff = f"{args.prefilter_cutoff_hz:g} Hz"
        print(
            f"pre-filter {cutoff}: analysis alone {analysis_plain_s * 1e3:.3f} -> {analysis_filtered_s * 1e3:.3f} "
            f"ms CPU/passage (+{(analysis_filtered_s - analysis_plain_s) * 1e3:.3f} ms); "
            f"worker {one[1] * 1e3:.3f} -> {one_filtered[1] * 1e3:.3f} ms CPU/passage "
            f"(+{(one_filtered[1] - one[1]) * 1e3:.3f} ms)"
        )
        print(
            f"targets: 2 processes >= {TARGET_PER_S:.0f} passages/s; CPU <= {TARGET_CPU_RATIO:.0f}x floor; "
            f"{args.stored} stored within noise of {n} (here {big[0] / one[0]:.2f}x the passages/s, "
            f"{big[1] / one[1]:.2f}x the CPU)"
        )
    finally:
        engine.dispose()
        admin.dispose()
        drop_database(name)


if __name__ == "__main__":
    main()
