"""A full garbage collection in a started API process, before and after its start-up objects
are frozen out of the collector (`app.main.freeze_startup_objects`, run by the app's lifespan).

The app is built as a server builds it (`create_app`, its OpenAPI schema included), in this
process, on a scratch SQLite database; then the objects the collector tracks are counted and a
full collection (``gc.collect()``) is timed, CPU of this process, median of 5, before and after
the freeze. The collector starts such a collection by itself after enough allocations (a few
thousand passages of new objects); each one held the event loop for its whole duration.

Run: .venv/bin/python bench/bench_gc.py
"""

from __future__ import annotations

import gc
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.config import Settings
from app.main import create_app, freeze_startup_objects


def full_collection_ms(repeats: int = 5) -> float:
    """CPU of one ``gc.collect()``, ms, the median of `repeats`."""
    times = []
    for _ in range(repeats):
        started = time.process_time()
        gc.collect()
        times.append(1e3 * (time.process_time() - started))
    return statistics.median(times)


def main() -> None:
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        app = create_app(Settings(database_url=f"sqlite:///{tmp}/gc.sqlite3"))
        app.openapi()
        tracked = len(gc.get_objects())
        before = full_collection_ms()
        freeze_startup_objects()
        after = full_collection_ms()
        print(f"objects the collector tracks in a started app: {tracked:,}")
        print(f"full collection, CPU ms: {before:.1f} before the freeze, {after:.3f} after it")
        print(f"objects frozen: {gc.get_freeze_count():,}")
        app.state.engine.dispose()


if __name__ == "__main__":
    main()
