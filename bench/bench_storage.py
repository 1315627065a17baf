"""Bytes per passage in PostgreSQL: compressed traces (q-delta-zstd-v1) beside raw float32 (f32le).

Simulates N passages with the project's simulator (the paper's healthy 20 m plate, 5-axle
truck, class A road, 15 gauges at 1 kHz; speeds uniform in 16-20 m/s, so 1,650-2,000 samples,
about 1,800; noise 2 % of each gauge's peak, ``MeasurementNoise(relative_to_peak=0.02)``, a
seed per passage), and stores the same passages into two scratch PostgreSQL databases, one
writing raw float32 (the legacy encoding: the baseline) and one the default compressed
encoding, each through ingestion's own ``prepare_passage`` + ``store_passage`` (the hot path
without HTTP), one transaction per passage. The worker processes them and a baseline over the
first day is activated (so DAF rows, accumulators, windows, DI, baseline bins and members all
exist, as on a monitored bridge). Then prints, for both databases in the same run:

* bytes per passage, all tables + indexes + TOAST (``pg_total_relation_size`` summed over the
  schema), as written and after ``VACUUM FULL``, beside the target (40 KB);
* the traces table alone, and the DAF and DI differences between the two databases;
* migration 0004 converting the float32 database: rows per second, and its size after;
* encode and decode time per passage (median, ms), beside the legacy float32 copy;
* the size at other quantisation steps and losslessly (float32 byte planes + zstd), and the
  zstd level measurement behind ``trace_codec.ZSTD_LEVEL``.

Run: ``.venv/bin/python bench/bench_storage.py [--passages 1000]``
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np
import zstandard
from pg_scratch import create_database, drop_database
from sqlalchemy import select, text

from app.api.schemas.common import validate_object
from app.api.schemas.passages import PassageIn
from app.clock import utc_now
from app.config import Settings
from app.db import trace_codec
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.migrate import migrate
from app.db.models import Bridge, DamageWindow, Passage, PassageDaf
from app.db.repositories import passages as passages_repo
from app.services.baselines import create_baseline
from app.services.ingestion import prepare_passage, store_passage
from app.worker.loop import Worker
from simulator import output
from simulator import scenario as scen
from tests.factories import make_bridge

TARGET_BYTES = 40_000
T0 = datetime(2026, 11, 1, tzinfo=UTC)
DAYS = 4  # about 250 passages a day at the default N: a busy bridge
NOISE_RELATIVE_TO_PEAK = 0.02

SIZE_SQL = text("""
    SELECT c.relname, pg_total_relation_size(c.oid)
    FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace
    WHERE n.nspname = 'public' AND c.relkind = 'r'
""")


def simulate(n: int) -> list[dict]:
    """N passage documents from the simulator (the ingestion JSON, as a vendor sends it)."""
    built = scen.build(scen.load_scenario(scen.SCENARIO_DIR / "paper_healthy_20ms.json"))
    speeds_m_s = np.random.default_rng(0).uniform(16.0, 20.0, size=n)
    documents = []
    for i, speed_m_s in enumerate(speeds_m_s):
        result = built.run(float(speed_m_s))
        documents.append(
            output.passage_document(
                result,
                built.vehicle,
                passage_id=f"sim-{i}",
                measured_at=T0 + timedelta(days=DAYS) * i / n,
                noise=output.MeasurementNoise(0.0, NOISE_RELATIVE_TO_PEAK, seed=i),
                temperature_c=10.0,
                lane=1,
            )
        )
    return documents


def load(url: str, documents: list[dict], encoding: str) -> None:
    """Ingest, process, and activate a baseline over the first day."""
    engine = build_engine(url)
    factory = session_factory(engine)
    settings = Settings(database_url=url)
    passages_repo.WRITE_ENCODING = encoding
    try:
        with unit_of_work(factory) as session:
            bridge = make_bridge(session, min_passages_per_bin=3)
            bridge_id = bridge.id
            registered = [s.code for s in bridge.sensors]
        for document in documents:
            now = utc_now()
            with unit_of_work(factory) as session:
                body = validate_object(PassageIn, document, "A passage")
                prepared = prepare_passage(body, registered, settings.max_samples_per_trace, now)
                assert store_passage(session, bridge_id, prepared, now).created
    finally:
        passages_repo.WRITE_ENCODING = trace_codec.DEFAULT_ENCODING
    Worker(factory, Settings(database_url=url, worker_batch_size=25)).drain()
    with unit_of_work(factory) as session:
        registered_bridge = session.get(Bridge, bridge_id)
        assert registered_bridge is not None
        create_baseline(
            session,
            registered_bridge,
            name="day 0",
            start=T0,
            end=T0 + timedelta(days=1),
            vehicle_class=None,
            activate=True,
            include_multiple_presence=False,
            now=utc_now(),
        )
    engine.dispose()


def sizes(url: str) -> dict[str, int]:
    engine = build_engine(url)
    with engine.connect() as connection:
        result = {name: int(size) for name, size in connection.execute(SIZE_SQL)}
    engine.dispose()
    return result


def vacuum_full(url: str) -> None:
    engine = build_engine(url).execution_options(isolation_level="AUTOCOMMIT")
    with engine.connect() as connection:
        connection.execute(text("VACUUM FULL ANALYZE"))
    engine.dispose()


def results(url: str) -> tuple[dict[tuple[str, int], float | None], dict[datetime, float | None]]:
    engine = build_engine(url)
    with unit_of_work(session_factory(engine), read_only=True) as session:
        dafs = {
            (vendor_id, sensor_id): daf
            for vendor_id, sensor_id, daf in session.execute(
                select(Passage.vendor_passage_id, PassageDaf.sensor_id, PassageDaf.daf).join(
                    Passage, Passage.id == PassageDaf.passage_id
                )
            )
        }
        di = dict(session.execute(select(DamageWindow.window_start, DamageWindow.di_percent)).all())
    engine.dispose()
    return dafs, di


def largest_change(before: Mapping[Any, float | None], after: Mapping[Any, float | None]) -> float:
    changes = [abs(b - a) for k, a in before.items() if a is not None and (b := after.get(k)) is not None]
    return max(changes, default=math.nan)  # nan: no window with a DI (too few passages)


def median_ms(function: Callable[[Any], object], arguments: list, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        for argument in arguments:
            started = time.perf_counter()
            function(argument)
            times.append(time.perf_counter() - started)
    return statistics.median(times) * 1e3


def codec_timings(documents: list[dict]) -> None:
    strains = [np.array(list(d["strain_microstrain"].values()), dtype="<f4") for d in documents[:200]]
    raw_bytes = [s.tobytes() for s in strains]
    encoded = [trace_codec.encode_traces(s) for s in strains]
    shape = {id(e): s.shape for e, s in zip(encoded, strains, strict=True)}
    print("\nper passage, median over", len(strains), "passages x 3 (ms):")
    legacy_encode = median_ms(lambda s: np.ascontiguousarray(s, dtype="<f4").tobytes(), strains)
    ours_encode = median_ms(
        lambda b: passages_repo.trace_columns(np.frombuffer(b, dtype="<f4").reshape(15, -1)), raw_bytes
    )
    legacy_decode = median_ms(lambda b: np.frombuffer(b, dtype="<f4").reshape(15, -1), raw_bytes)
    ours_decode = median_ms(
        lambda e: trace_codec.decode_traces(e.data, e.encoding, e.step_microstrain, *shape[id(e)]), encoded
    )
    print(f"  {'':<34} {'f32le (baseline)':>17} {trace_codec.DEFAULT_ENCODING:>17}")
    print(f"  {'encode (ingestion hot path)':<34} {legacy_encode:>17.3f} {ours_encode:>17.3f}")
    print(f"  {'decode (worker, reprocess)':<34} {legacy_decode:>17.3f} {ours_decode:>17.3f}")
    worst = max(
        float(np.abs(trace_codec.decode_traces(e.data, e.encoding, e.step_microstrain, *s.shape) - s).max())
        for e, s in zip(encoded, strains, strict=True)
    )
    print(
        f"  largest |decoded - float32| {worst:.5f} microstrain "
        f"(bound: step / 2 = {trace_codec.DEFAULT_STEP_MICROSTRAIN / 2:.5f})"
    )

    print(
        f"\nquantisation step (DEFAULT_STEP_MICROSTRAIN = 2**{math.log2(trace_codec.DEFAULT_STEP_MICROSTRAIN):.0f}), traces only:"
    )
    print(f"  {'step microstrain':<30} {'max error':>10} {'bytes/passage':>14}")
    for exponent in (-10, -7, -4):
        step = 2.0**exponent
        n_bytes = statistics.mean(
            len(trace_codec.encode_traces(s, step_microstrain=step).data) for s in strains
        )
        print(f"  {f'2**{exponent} = {step:.6g}':<30} {step / 2:>10.5f} {n_bytes:>14.0f}")
    compressor = zstandard.ZstdCompressor(level=trace_codec.ZSTD_LEVEL)
    lossless = statistics.mean(
        len(compressor.compress(np.ascontiguousarray(s.view(np.uint8).reshape(-1, 4).T).tobytes()))
        for s in strains
    )
    print(f"  {'lossless: float32 byte planes':<30} {0:>10.5f} {lossless:>14.0f}")

    print(f"\nzstd level (trace_codec.ZSTD_LEVEL = {trace_codec.ZSTD_LEVEL}), traces only:")
    print(f"  {'level':>5} {'bytes/passage':>14} {'encode ms':>10}")
    for level in (1, 3, 6, 9, 19):
        n_bytes = statistics.mean(len(trace_codec.encode_traces(s, zstd_level=level).data) for s in strains)
        ms = median_ms(functools.partial(trace_codec.encode_traces, zstd_level=level), strains, 1)
        print(f"  {level:>5} {n_bytes:>14.0f} {ms:>10.3f}")


def migration_timing(url: str, n: int) -> None:
    """Migration 0004 on the float32 database: back to the schema before it, then up again."""
    migrate(
        url, "0004-1", down=True
    )  # to the revision before 0004; its rows are f32le already: only the columns change
    started = time.perf_counter()
    migrate(url, "head")
    elapsed = time.perf_counter() - started
    right_after = sum(sizes(url).values()) / n
    vacuum_full(url)
    vacuumed = sum(sizes(url).values()) / n
    print(
        f"\nmigration 0004 on the float32 database: {n} rows compressed in {elapsed:.1f} s "
        f"({n / elapsed:.0f} rows/s, schema changes included); bytes per passage "
        f"{right_after:.0f} right after (old row versions still there), {vacuumed:.0f} after VACUUM FULL"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passages", type=int, default=1000)
    args = parser.parse_args()
    n = args.passages
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())} ({os.cpu_count()} cores)")
    started = time.perf_counter()
    documents = simulate(n)
    n_samples = [len(next(iter(d["strain_microstrain"].values()))) for d in documents]
    print(
        f"simulated {n} passages in {time.perf_counter() - started:.1f} s: 15 gauges x "
        f"{min(n_samples)}-{max(n_samples)} samples (mean {statistics.mean(n_samples):.0f}), "
        f"noise {NOISE_RELATIVE_TO_PEAK:.0%} of each gauge's peak"
    )

    encodings = (trace_codec.F32LE, trace_codec.DEFAULT_ENCODING)
    databases = {encoding: create_database("shm_bench_storage") for encoding in encodings}
    try:
        measured: dict[str, dict[str, dict[str, int]]] = {}
        for encoding, (_, url) in databases.items():
            started = time.perf_counter()
            load(url, documents, encoding)
            print(f"{encoding}: ingested and processed in {time.perf_counter() - started:.1f} s")
            measured[encoding] = {"as written": sizes(url)}
            vacuum_full(url)
            measured[encoding]["after VACUUM FULL"] = sizes(url)

        print(f"\nPostgreSQL bytes per passage, {n} passages, all tables + indexes + TOAST:")
        print(f"  {'':<34} {'f32le (baseline)':>17} {trace_codec.DEFAULT_ENCODING:>17} {'target':>8}")
        for state in ("as written", "after VACUUM FULL"):
            totals = [sum(measured[e][state].values()) / n for e in encodings]
            print(f"  {'total, ' + state:<34} {totals[0]:>17.0f} {totals[1]:>17.0f} {TARGET_BYTES:>8}")
            traces = [measured[e][state]["passage_traces"] / n for e in encodings]
            print(f"  {'  of it passage_traces':<34} {traces[0]:>17.0f} {traces[1]:>17.0f}")
        vacuumed = [sum(measured[e]["after VACUUM FULL"].values()) / n for e in encodings]
        print(f"  ratio (after VACUUM FULL): {vacuumed[0] / vacuumed[1]:.2f}x smaller")
        print("  largest tables after VACUUM FULL (bytes per passage):")
        compressed = measured[trace_codec.DEFAULT_ENCODING]["after VACUUM FULL"]
        legacy = measured[trace_codec.F32LE]["after VACUUM FULL"]
        for name in sorted(compressed, key=compressed.get, reverse=True)[:6]:  # type: ignore[arg-type]
            print(f"    {name:<32} {legacy[name] / n:>17.0f} {compressed[name] / n:>17.0f}")

        (dafs_raw, di_raw), (dafs_q, di_q) = (results(databases[e][1]) for e in encodings)
        daf_change, di_change = largest_change(dafs_raw, dafs_q), largest_change(di_raw, di_q)
        print(
            f"\nsame passages, compressed against float32: largest DAF change {daf_change:.2e}, "
            f"largest window DI change {di_change:.2e} percentage points ({len(di_raw)} windows)"
        )
        migration_timing(databases[trace_codec.F32LE][1], n)
        codec_timings(documents)
    finally:
        for name, _ in databases.values():
            drop_database(name)
    print(f"\nload average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
