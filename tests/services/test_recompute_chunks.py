"""An activation recomputed in chunks of windows stores what one pass over all of them stores.

Many windows are read in consecutive start ranges (on PostgreSQL one query, its parts possibly
run by parallel workers and handed over in any order: the test also hands them over reversed);
a range also holds accumulators of windows that were not asked for, and of another vehicle
class, which must change nothing.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import insert, text

from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import Baseline, Bridge, DamageWindow, WindowAccumulator
from app.db.repositories.windows import StoredWindows, WindowRange, windows_between
from app.services import damage_index
from app.services.baselines import activate_baseline
from tests.factories import add_active_baseline, make_bridge

T0 = datetime(2026, 3, 1, tzinfo=UTC)
N_WINDOWS = 11
N_BINS = 12
CLASS = "1+1+3"


def _load(session) -> int:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    now = datetime.now(UTC)
    bridge = make_bridge(session, min_passages_per_bin=2)
    add_active_baseline(
        session,
        bridge,
        T0 - timedelta(days=30),
        lambda b: 1.1 + 0.01 * b,
        n_bins=N_BINS,
        count=10,
        n_passages=600,
    )
    days = [d for d in range(N_WINDOWS + 1) if d != 6]  # day 6 has accumulators but no window
    session.execute(
        insert(DamageWindow),
        [
            {
                "bridge_id": bridge.id,
                "window_start": T0 + timedelta(days=d),
                "window_end": T0 + timedelta(days=d + 1),
                "n_passages": 50,
                "di_by_group_percent": {},
                "n_bins": 0,
                "n_cells": 0,
                "updated_at": now,
            }
            for d in days
        ],
    )
    cells = []
    for d in range(N_WINDOWS + 1):
        for vehicle_class in (CLASS, "1+2"):
            for s in bridge.sensors:
                for b in rng.choice(N_BINS + 3, size=N_BINS, replace=False):  # some bins off the baseline
                    n = int(rng.integers(1, 6))
                    mean = 1.1 + 0.01 * b + rng.normal(0, 0.02)
                    cells.append(
                        {
                            "bridge_id": bridge.id,
                            "window_start": T0 + timedelta(days=d),
                            "vehicle_class": vehicle_class,
                            "sensor_id": s.id,
                            "velocity_bin": 40 + int(b),
                            "count": n,
                            "sum_daf": n * mean,
                            "sum_sq_daf": n * mean * mean,
                        }
                    )
    session.execute(insert(WindowAccumulator), cells)
    return bridge.id


#: Parallel plans however small the tables, so the ranges' parts arrive as the workers finish.
CHEAP_PARALLEL = (
    "parallel_setup_cost = 0",
    "parallel_tuple_cost = 0",
    "min_parallel_table_scan_size = 0",
    "min_parallel_index_scan_size = 0",
)


def _activated(factory, bridge_id: int) -> StoredWindows:  # type: ignore[no-untyped-def]
    with factory() as session:
        if session.get_bind().dialect.name == "postgresql":
            for setting in CHEAP_PARALLEL:
                session.execute(text(f"SET LOCAL {setting}"))
        bridge = session.get(Bridge, bridge_id)
        activate_baseline(session, bridge, session.get(Baseline, bridge.active_baseline_id), T0)
        stored = windows_between(session, WindowRange(bridge_id, None, None, 1000))
        # A refresh of every window returns each one's DI, whatever order the chunks came in.
        returned = damage_index.refresh_windows(session, bridge, None, T0)
        assert returned == dict(zip(stored.window_start, stored.di_percent, strict=True))
        session.rollback()
    return stored


def _in_reverse(read):  # type: ignore[no-untyped-def]
    """The chunks handed over last first, as parallel workers may finish them."""
    return lambda *args: reversed(list(read(*args)))


@pytest.mark.parametrize("arrival", ["as read", "reversed"])
def test_chunks_store_what_one_pass_stores(
    database_url: str, monkeypatch: pytest.MonkeyPatch, arrival: str
) -> None:
    engine = build_engine(database_url)
    factory = session_factory(engine)
    try:
        with unit_of_work(factory) as session:
            bridge_id = _load(session)
        one_pass = _activated(factory, bridge_id)
        monkeypatch.setattr(damage_index, "CHUNK_WINDOWS", 2)  # 11 windows: chunks of 2 or 3
        if arrival == "reversed":
            chunks = damage_index.accumulator_array_chunks
            monkeypatch.setattr(damage_index, "accumulator_array_chunks", _in_reverse(chunks))
        chunked = _activated(factory, bridge_id)
    finally:
        engine.dispose()
    assert one_pass.n_windows == N_WINDOWS
    assert all(di is not None for di in one_pass.di_percent)
    assert all(score is not None for score in one_pass.damage_score)
    recomputed = ("di_percent", "di_noise_floor_percent", "damage_score", "damage_score_p_value")
    for name in StoredWindows._fields:
        whole, part = getattr(one_pass, name), getattr(chunked, name)
        if name in recomputed:
            assert part == pytest.approx(whole, rel=1e-12), name
        else:
            assert part == whole, name
