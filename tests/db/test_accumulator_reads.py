"""Accumulator reads give back exactly the stored cells, whole and by start ranges.

The packed read carries a cell's sensor and velocity bin as one 64-bit key; the ends of both
ranges (the largest sensor id, negative and large bins) must come back unchanged.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
from sqlalchemy import insert

from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import WindowAccumulator
from app.db.repositories.windows import accumulator_array_chunks, accumulator_arrays
from tests.factories import make_bridge

T0 = datetime(2026, 5, 1, tzinfo=UTC)
SENSOR_IDS = (1, 77, 2**31 - 1)  # no key to sensors on this table: any stored id reads back
BINS = (-40, -1, 0, 1, 63, 2**31 - 1)


def test_stored_cells_read_back_exactly(database_url: str) -> None:
    engine = build_engine(database_url)
    factory = session_factory(engine)
    rows = [
        {
            "window_start": T0 + timedelta(days=d),
            "vehicle_class": "1+1+3",
            "sensor_id": s,
            "velocity_bin": b,
            "count": 1 + d + i,
            "sum_daf": 1.0 + 0.001 * (d + i) + 2**-40,
            "sum_sq_daf": 1.0,
        }
        for d in range(3)
        for i, (s, b) in enumerate((s, b) for s in SENSOR_IDS for b in BINS)
    ]
    try:
        with unit_of_work(factory) as session:
            bridge_id = make_bridge(session).id
            session.execute(insert(WindowAccumulator), [{"bridge_id": bridge_id, **r} for r in rows])
        with factory() as session:
            whole = accumulator_arrays(session, bridge_id, "1+1+3", None)
            parts = dict(
                accumulator_array_chunks(
                    session, bridge_id, "1+1+3", [(T0, T0), (T0 + timedelta(days=1), T0 + timedelta(days=2))]
                )
            )
    finally:
        engine.dispose()
    expected = sorted(
        (
            int((r["window_start"] - datetime(1970, 1, 1, tzinfo=UTC)) / timedelta(microseconds=1)),
            r["sensor_id"],
            r["velocity_bin"],
            r["count"],
            r["sum_daf"],
        )
        for r in rows
    )

    def cells(a) -> list[tuple[int, int, int, int, float]]:  # type: ignore[no-untyped-def]
        return sorted(
            zip(
                a.window_start_us.tolist(),
                a.sensor_id.tolist(),
                a.velocity_bin.tolist(),
                a.count.tolist(),
                a.sum_daf.tolist(),
                strict=True,
            )
        )

    assert cells(whole) == expected
    assert sorted(parts) == [0, 1]
    assert len(parts[0].count) == len(rows) // 3
    assert sorted(cells(parts[0]) + cells(parts[1])) == expected
    assert whole.sensor_id.dtype == np.int64 and whole.velocity_bin.dtype == np.int64
