"""Per-sensor DAF rows of processed passages."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import insert, select, text
from sqlalchemy.orm import Session

from app.db.models import Passage, PassageDaf, PassageStatus
from app.db.repositories.arrays import (
    Float8Array,
    Int4Array,
    Int8Array,
    fetch_columns,
    is_postgresql,
    sqlite_epoch_us,
)

_INSERT_DAFS_PG = text("""
    INSERT INTO passage_dafs (passage_id, sensor_id, daf)
    SELECT p, s, NULLIF(d, 'NaN')
    FROM unnest(CAST(:passage_id AS bigint[]), CAST(:sensor_id AS integer[]),
                CAST(:daf AS double precision[])) AS v(p, s, d)
""")


def insert_dafs(session: Session, passage_id: np.ndarray, sensor_id: np.ndarray, daf: np.ndarray) -> None:
    """Insert (passage_id, sensor_id, daf) rows, one per entry; a non-finite DAF is stored as NULL.

    One array statement on PostgreSQL.
    """
    if not len(passage_id):
        return
    if is_postgresql(session):
        # NaN = NaN holds in PostgreSQL, so NULLIF turns the undefined DAFs into NULL.
        session.execute(
            _INSERT_DAFS_PG,
            {
                "passage_id": Int8Array(passage_id),
                "sensor_id": Int4Array(sensor_id),
                "daf": Float8Array(np.where(np.isfinite(daf), daf, np.nan)),
            },
        )
        return
    dafs = [v if math.isfinite(v) else None for v in daf.tolist()]
    session.execute(
        insert(PassageDaf),
        [
            {"passage_id": p, "sensor_id": s, "daf": d}
            for p, s, d in zip(passage_id.tolist(), sensor_id.tolist(), dafs, strict=True)
        ],
    )


@dataclass(frozen=True)
class WindowDafRows:
    """DAF rows of some windows' passages, as columns, one entry per (passage, sensor)."""

    window_start_us: np.ndarray  # int64, microseconds since the Unix epoch (UTC)
    sensor_id: np.ndarray
    velocity_bin: np.ndarray
    temperature_c: np.ndarray
    daf: np.ndarray


_WINDOW_DAFS_PG = (
    "SELECT CAST(p.window_start AS timestamptz), CAST(d.sensor_id AS integer),"
    " CAST(p.velocity_bin AS integer), CAST(p.temperature_c AS double precision),"
    " CAST(d.daf AS double precision)"
    " FROM passages AS p JOIN passage_dafs AS d ON d.passage_id = p.id"
    " WHERE p.bridge_id = %(bridge_id)s AND p.vehicle_class = %(vehicle_class)s"
    " AND p.status = %(processed)s AND NOT p.multiple_presence"
    " AND p.temperature_c IS NOT NULL AND d.daf IS NOT NULL"
    " AND p.measured_at >= %(first)s AND p.measured_at < %(end)s"
    " AND p.window_start = ANY(%(window_starts)s)"
)


def window_daf_rows(
    session: Session, bridge_id: int, vehicle_class: str, window_starts: Sequence[datetime], window_s: int
) -> WindowDafRows:
    """The DAF rows of the processed single-truck passages of one class with a temperature in
    the given windows: what the temperature-binned damage score reads (one query).

    The windows' span of ``measured_at`` bounds the scan on the passages' (bridge, measured_at)
    index; the list of starts picks the windows.
    """
    if not window_starts:
        empty = np.empty(0, dtype=np.int64)
        return WindowDafRows(empty, empty, empty, np.empty(0), np.empty(0))
    first, end = min(window_starts), max(window_starts) + timedelta(seconds=window_s)
    p, d = Passage, PassageDaf
    portable = (
        select(sqlite_epoch_us(p.window_start), d.sensor_id, p.velocity_bin, p.temperature_c, d.daf)
        .join(d, d.passage_id == p.id)
        .where(
            p.bridge_id == bridge_id,
            p.vehicle_class == vehicle_class,
            p.status == PassageStatus.PROCESSED,
            p.multiple_presence.is_(False),
            p.temperature_c.is_not(None),
            d.daf.is_not(None),
            p.measured_at >= first,
            p.measured_at < end,
            p.window_start.in_(list(window_starts)),
        )
    )
    params = {
        "bridge_id": bridge_id,
        "vehicle_class": vehicle_class,
        "processed": str(PassageStatus.PROCESSED),
        "first": first,
        "end": end,
        "window_starts": list(window_starts),
    }
    columns = fetch_columns(
        session, _WINDOW_DAFS_PG, portable, ("timestamp_us", "int4", "int4", "float8", "float8"), params
    )
    return WindowDafRows(*columns)
