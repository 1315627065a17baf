"""Baselines and their bins."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import ColumnElement, and_, delete, func, insert, literal, select, update
from sqlalchemy.orm import Session

from app.db.models import (
    DAF_PENDING_STATUSES,
    Baseline,
    BaselineBin,
    BaselineMember,
    Bridge,
    Passage,
    PassageDaf,
    PassageStatus,
)
from app.db.repositories.arrays import fetch_columns


def active_baseline_id(session: Session, bridge_id: int) -> int | None:
    """The bridge's active baseline as committed now (read fresh, not from the identity map)."""
    return session.scalar(select(Bridge.active_baseline_id).where(Bridge.id == bridge_id))


def get_baseline(session: Session, baseline_id: int) -> Baseline | None:
    return session.get(Baseline, baseline_id)


def baselines_by_ids(session: Session, baseline_ids: Sequence[int]) -> dict[int, Baseline]:
    """The given baselines by id, in one query (the bridges list's active baselines)."""
    if not baseline_ids:
        return {}
    rows = session.scalars(select(Baseline).where(Baseline.id.in_(sorted(set(baseline_ids)))))
    return {b.id: b for b in rows}


def baseline_bins(session: Session, baseline_id: int) -> list[BaselineBin]:
    return list(
        session.scalars(
            select(BaselineBin)
            .where(BaselineBin.baseline_id == baseline_id)
            .order_by(BaselineBin.sensor_id, BaselineBin.velocity_bin)
        )
    )


def count_bins(session: Session, baseline_id: int) -> int:
    stmt = select(func.count()).select_from(BaselineBin).where(BaselineBin.baseline_id == baseline_id)
    return int(session.scalar(stmt) or 0)


def baselines_after(session: Session, bridge_id: int, after_id: int | None, limit: int) -> list[Baseline]:
    """A bridge's baselines by id, after ``after_id`` (keyset pagination)."""
    stmt = select(Baseline).where(Baseline.bridge_id == bridge_id).order_by(Baseline.id).limit(limit)
    if after_id is not None:
        stmt = stmt.where(Baseline.id > after_id)
    return list(session.scalars(stmt))


@dataclass(frozen=True)
class ScoreCalibrationRow:
    """A baseline's stored score calibration (`app.analysis.damage_score.ScoreCalibration`)."""

    mean_z2: float
    dispersion: float
    n_pseudo_windows: int
    passages_per_window: int
    third_cumulant: float | None = None  # None: calibrated before it was measured
    tail_guard: float | None = None  # None: calibrated before the guard existed (1)
    # The temperature bin width its cells were split by, each with its own sd; None: velocity
    # cells and the sensors' pooled sd.
    temperature_bin_width_c: float | None = None


@dataclass(frozen=True)
class BinArrays:
    """A baseline's bins as columns (one entry per (sensor, velocity bin)), and its calibration."""

    vehicle_class: str
    sensor_id: np.ndarray  # int64
    velocity_bin: np.ndarray  # int64
    count: np.ndarray  # int64
    mean_daf: np.ndarray  # float64
    std_daf: np.ndarray  # float64, sample std (ddof=1); 0 where count < 2
    calibration: ScoreCalibrationRow | None = None  # None: never calibrated
    # A temperature-binned calibration's (sensor, velocity x temperature) cells, with the cell key
    # (`app.analysis.temperature_bins.cell_keys`) in ``velocity_bin``: filled by the service
    # from the members' DAF rows (`app.services.damage_index.load_bins`).
    score_cells: BinArrays | None = None


_BINS_PG = (
    "SELECT CAST(sensor_id AS integer), CAST(velocity_bin AS integer), CAST(count AS bigint),"
    " CAST(mean_daf AS double precision), CAST(std_daf AS double precision)"
    " FROM baseline_bins WHERE baseline_id = %(baseline_id)s"
)


def baseline_bin_arrays(session: Session, baseline_id: int) -> BinArrays | None:
    """The class, bins and score calibration of a baseline (None when there is no such baseline)."""
    head = session.execute(
        select(
            Baseline.vehicle_class,
            Baseline.score_mean_z2,
            Baseline.score_dispersion,
            Baseline.score_n_pseudo_windows,
            Baseline.score_passages_per_window,
            Baseline.score_third_cumulant,
            Baseline.score_tail_guard,
            Baseline.score_temperature_bin_width_c,
        ).where(Baseline.id == baseline_id)
    ).first()
    if head is None:
        return None
    vehicle_class, mean_z2, dispersion, n_pseudo, per_window, third, guard, width = head
    b = BaselineBin
    portable = select(b.sensor_id, b.velocity_bin, b.count, b.mean_daf, b.std_daf).where(
        b.baseline_id == baseline_id
    )
    columns = fetch_columns(
        session,
        _BINS_PG,
        portable,
        ("int4", "int4", "int8", "float8", "float8"),
        {"baseline_id": baseline_id},
    )
    calibration = (
        ScoreCalibrationRow(
            float(mean_z2),
            float(dispersion),
            int(n_pseudo or 0),
            int(per_window or 0),
            None if third is None else float(third),
            None if guard is None else float(guard),
            None if width is None else float(width),
        )
        if mean_z2 is not None and dispersion is not None
        else None
    )
    sensor_id, velocity_bin, count, mean_daf, std_daf = columns
    return BinArrays(vehicle_class, sensor_id, velocity_bin, count, mean_daf, std_daf, calibration)


def _counted_passages(
    bridge_id: int, start: datetime, end: datetime, include_multiple_presence: bool
) -> ColumnElement[bool]:
    condition = and_(
        Passage.bridge_id == bridge_id,
        Passage.status == PassageStatus.PROCESSED,
        Passage.measured_at >= start,
        Passage.measured_at < end,
    )
    if not include_multiple_presence:
        condition = and_(condition, Passage.multiple_presence.is_(False))
    return condition


def unfinished_in_period(session: Session, bridge_id: int, start: datetime, end: datetime) -> int:
    """Passages of the period still without their DAF (queued, processing, awaiting their
    bridge's f1): a baseline would miss them."""
    stmt = (
        select(func.count())
        .select_from(Passage)
        .where(
            Passage.bridge_id == bridge_id,
            Passage.status.in_(DAF_PENDING_STATUSES),
            Passage.measured_at >= start,
            Passage.measured_at < end,
        )
    )
    return int(session.scalar(stmt) or 0)


def baseline_named(session: Session, bridge_id: int, name: str) -> Baseline | None:
    return session.scalar(select(Baseline).where(Baseline.bridge_id == bridge_id, Baseline.name == name))


def class_counts(
    session: Session, bridge_id: int, start: datetime, end: datetime, include_multiple_presence: bool
) -> list[tuple[str, int]]:
    """Processed passages per vehicle class in a period, most frequent first."""
    stmt = (
        select(Passage.vehicle_class, func.count())
        .where(_counted_passages(bridge_id, start, end, include_multiple_presence))
        .group_by(Passage.vehicle_class)
        .order_by(func.count().desc(), Passage.vehicle_class)
    )
    return [(str(row[0]), int(row[1])) for row in session.execute(stmt)]


def add_members(session: Session, baseline: Baseline, include_multiple_presence: bool) -> int:
    """Record the processed passages of the baseline's period and class as its members.

    Membership is stored, not re-derived: a passage committed later (ids on PostgreSQL
    are not handed out in commit order) never joins a baseline built before it.
    """
    chosen = select(literal(baseline.id), Passage.id).where(
        _counted_passages(
            baseline.bridge_id, baseline.period_start, baseline.period_end, include_multiple_presence
        ),
        Passage.vehicle_class == baseline.vehicle_class,
    )
    session.execute(insert(BaselineMember).from_select(["baseline_id", "passage_id"], chosen))
    return count_members(session, baseline.id)


def count_members(session: Session, baseline_id: int) -> int:
    stmt = select(func.count()).select_from(BaselineMember).where(BaselineMember.baseline_id == baseline_id)
    return int(session.scalar(stmt) or 0)


def member_daf_sums(session: Session, baseline_id: int) -> list[tuple[int, int, int, float, float]]:
    """(sensor_id, velocity_bin, count, sum, sum of squares) of DAF over a baseline's members.

    Sums, not means, come out of SQL: SQLite has no standard deviation, and the
    sums are what the accumulators hold, so both paths share one formula.
    """
    stmt = (
        select(
            PassageDaf.sensor_id,
            Passage.velocity_bin,
            func.count(PassageDaf.daf),
            func.sum(PassageDaf.daf),
            func.sum(PassageDaf.daf * PassageDaf.daf),
        )
        .join(BaselineMember, BaselineMember.passage_id == PassageDaf.passage_id)
        .join(Passage, Passage.id == PassageDaf.passage_id)
        .where(
            BaselineMember.baseline_id == baseline_id,
            Passage.status == PassageStatus.PROCESSED,
            PassageDaf.daf.is_not(None),
        )
        .group_by(PassageDaf.sensor_id, Passage.velocity_bin)
    )
    rows: list[Any] = list(session.execute(stmt))
    return [(int(r[0]), int(r[1]), int(r[2]), float(r[3]), float(r[4])) for r in rows]


@dataclass(frozen=True)
class MemberDafs:
    """A baseline's member passages, one row each (`member_daf_matrix`)."""

    daf: np.ndarray  # (n_passages, n_sensors), NaN where a passage has no DAF for a sensor
    velocity_bin: np.ndarray  # int64, (n_passages,)
    temperature_c: np.ndarray  # float64, NaN where the passage has none
    multiple_presence: np.ndarray  # bool


def member_daf_matrix(session: Session, baseline_id: int, sensor_ids: Sequence[int]) -> MemberDafs:
    """Each member passage's DAF per sensor, velocity bin, temperature and flag, in one query.

    ``daf`` columns are in ``sensor_ids`` order. The same rows as `member_daf_sums` sums
    (processed members, non-null DAF), so a calibration sees exactly the passages the bins were
    built from.
    """
    stmt = (
        select(
            PassageDaf.passage_id,
            Passage.velocity_bin,
            PassageDaf.sensor_id,
            PassageDaf.daf,
            Passage.temperature_c,  # NULL reads as NaN in a float array
            Passage.multiple_presence,
        )
        .join(BaselineMember, BaselineMember.passage_id == PassageDaf.passage_id)
        .join(Passage, Passage.id == PassageDaf.passage_id)
        .where(
            BaselineMember.baseline_id == baseline_id,
            Passage.status == PassageStatus.PROCESSED,
            PassageDaf.daf.is_not(None),
        )
    )
    rows = session.execute(stmt).all()
    if not rows:
        empty = np.empty(0)
        return MemberDafs(np.empty((0, len(sensor_ids))), empty.astype(np.int64), empty, empty.astype(bool))
    table = np.array(rows, dtype=np.float64)
    passage_ids, passage_row = np.unique(table[:, 0].astype(np.int64), return_inverse=True)
    order = np.argsort(np.asarray(sensor_ids, dtype=np.int64))
    sorted_ids = np.asarray(sensor_ids, dtype=np.int64)[order]
    sensor = table[:, 2].astype(np.int64)
    pos = np.clip(np.searchsorted(sorted_ids, sensor), 0, max(len(sorted_ids) - 1, 0))
    known = sorted_ids[pos] == sensor if len(sorted_ids) else np.zeros(len(sensor), bool)
    daf = np.full((len(passage_ids), len(sensor_ids)), np.nan)
    daf[passage_row[known], order[pos[known]]] = table[known, 3]
    velocity_bin = np.zeros(len(passage_ids), dtype=np.int64)
    velocity_bin[passage_row] = table[:, 1].astype(np.int64)
    temperature_c = np.full(len(passage_ids), np.nan)
    temperature_c[passage_row] = table[:, 4]
    multiple_presence = np.zeros(len(passage_ids), dtype=bool)
    multiple_presence[passage_row] = table[:, 5] > 0
    return MemberDafs(daf, velocity_bin, temperature_c, multiple_presence)


def store_calibration(session: Session, baseline: Baseline, calibration: ScoreCalibrationRow) -> None:
    baseline.score_mean_z2 = calibration.mean_z2
    baseline.score_dispersion = calibration.dispersion
    baseline.score_n_pseudo_windows = calibration.n_pseudo_windows
    baseline.score_passages_per_window = calibration.passages_per_window
    baseline.score_third_cumulant = calibration.third_cumulant
    baseline.score_tail_guard = calibration.tail_guard
    baseline.score_temperature_bin_width_c = calibration.temperature_bin_width_c


def replace_bins(session: Session, baseline_id: int, bins: Sequence[BaselineBin]) -> None:
    """Replace a baseline's bins, and touch its bridge's row.

    Workers cache the active baseline's bins keyed by the bridge row's version
    (`app.db.repositories.windows.BridgeState`): updating the row, even to the same
    values, gives it a new version, so no worker keeps using the bins replaced here.
    New baselines need no touch: their id is new, and activating one updates the row.
    """
    session.execute(delete(BaselineBin).where(BaselineBin.baseline_id == baseline_id))
    session.add_all(bins)
    bridge_id = select(Baseline.bridge_id).where(Baseline.id == baseline_id).scalar_subquery()
    session.execute(
        update(Bridge).where(Bridge.id == bridge_id).values(active_baseline_id=Bridge.active_baseline_id)
    )
