"""Read models for baselines, damage-index windows and DAF patterns."""

from __future__ import annotations


from datetime import datetime

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.analysis.binning import bin_bounds_m_s
from app.analysis.damage_index import mean_and_std_from_sums
from app.api.schemas.baselines import BaselineBinRead, BaselineDetail, BaselineRead
from app.api.schemas.damage import BaselineRef, DafPattern, PatternCell, WindowRead
from app.db.models import Baseline, BaselineBin, Bridge, DamageWindow, WindowAccumulator
from app.db.repositories.baselines import baseline_bins
from app.errors import NotFound


def require_baseline(session: Session, bridge_id: int, baseline_id: int) -> Baseline:
    baseline = session.get(Baseline, baseline_id)
    if baseline is None or baseline.bridge_id != bridge_id:
        raise NotFound(f"Bridge {bridge_id} has no baseline with id {baseline_id}.")
    return baseline


def baseline_read(session: Session, bridge: Bridge, baseline: Baseline) -> BaselineRead:
    n_bins = session.scalar(
        select(func.count()).select_from(BaselineBin).where(BaselineBin.baseline_id == baseline.id)
    )
    return BaselineRead(
        id=baseline.id, bridge_id=baseline.bridge_id, name=baseline.name,
        start=baseline.period_start, end=baseline.period_end, vehicle_class=baseline.vehicle_class,
        n_passages=baseline.n_passages, n_bins=int(n_bins or 0),
        active=bridge.active_baseline_id == baseline.id, created_at=baseline.created_at,
    )


def baseline_detail(session: Session, bridge: Bridge, baseline: Baseline) -> BaselineDetail:
    sensors = {s.id: s for s in bridge.sensors}
    bins = []
    for b in baseline_bins(session, baseline.id):
        low, high = bin_bounds_m_s(b.velocity_bin, bridge.velocity_bin_m_s)
        sensor = sensors[b.sensor_id]
        bins.append(BaselineBinRead(
            sensor_code=sensor.code, group=sensor.sensor_group, velocity_bin=b.velocity_bin,
            speed_low_m_s=low, speed_high_m_s=high, count=b.count, mean_daf=b.mean_daf,
            std_daf=b.std_daf,
        ))
    summary = baseline_read(session, bridge, baseline)
    return BaselineDetail(**summary.model_dump(), bins=bins)


def baseline_ref(session: Session, baseline_id: int | None) -> BaselineRef | None:
    if baseline_id is None:
        return None
    baseline = session.get(Baseline, baseline_id)
    if baseline is None:
        return None
    return BaselineRef(id=baseline.id, name=baseline.name, vehicle_class=baseline.vehicle_class)


def window_read(window: DamageWindow) -> WindowRead:
    return WindowRead(
        window_start=window.window_start, window_end=window.window_end,
        di_percent=window.di_percent, di_by_group_percent=window.di_by_group_percent or {},
        n_passages=window.n_passages, n_bins=window.n_bins, n_cells=window.n_cells,
        coverage=window.coverage, baseline_id=window.baseline_id,
    )


def _pattern_sums(
    session: Session, bridge_id: int, start: datetime | None, end: datetime | None, vehicle_class: str
) -> dict[tuple[int, int], tuple[int, float, float]]:
    stmt = (
        select(
            WindowAccumulator.sensor_id, WindowAccumulator.velocity_bin,
            func.sum(WindowAccumulator.count), func.sum(WindowAccumulator.sum_daf),
            func.sum(WindowAccumulator.sum_sq_daf),
        )
        .where(WindowAccumulator.bridge_id == bridge_id,
               WindowAccumulator.vehicle_class == vehicle_class)
        .group_by(WindowAccumulator.sensor_id, WindowAccumulator.velocity_bin)
    )
    if start is not None:
        stmt = stmt.where(WindowAccumulator.window_start >= start)
    if end is not None:
        stmt = stmt.where(WindowAccumulator.window_start < end)
    return {(int(s), int(b)): (int(n), float(t), float(t2)) for s, b, n, t, t2 in session.execute(stmt)}


def most_frequent_class(session: Session, bridge_id: int) -> str | None:
    return session.scalar(
        select(WindowAccumulator.vehicle_class)
        .where(WindowAccumulator.bridge_id == bridge_id)
        .group_by(WindowAccumulator.vehicle_class)
        .order_by(func.sum(WindowAccumulator.count).desc(), WindowAccumulator.vehicle_class)
        .limit(1)
    )


def daf_pattern(
    session: Session, bridge: Bridge, start: datetime | None, end: datetime | None,
    vehicle_class: str | None,
) -> DafPattern:
    """Mean DAF and count per sensor and bin in a period, beside the active baseline's."""
    baseline = session.get(Baseline, bridge.active_baseline_id) if bridge.active_baseline_id else None
    chosen = vehicle_class or (baseline.vehicle_class if baseline else most_frequent_class(session, bridge.id))
    sums = _pattern_sums(session, bridge.id, start, end, chosen) if chosen else {}
    reference = (
        {(b.sensor_id, b.velocity_bin): b for b in baseline_bins(session, baseline.id)}
        if baseline is not None and baseline.vehicle_class == chosen else {}
    )
    keys = sorted(sums.keys() | reference.keys())
    counts = np.array([sums.get(k, (0, 0.0, 0.0))[0] for k in keys])
    totals = np.array([sums.get(k, (0, 0.0, 0.0))[1] for k in keys])
    totals_sq = np.array([sums.get(k, (0, 0.0, 0.0))[2] for k in keys])
    means, stds = mean_and_std_from_sums(counts, totals, totals_sq) if keys else ([], [])
    sensors = {s.id: s for s in bridge.sensors}
    order = {s.id: i for i, s in enumerate(bridge.sensors)}
    cells = []
    for k, n, mean, std in sorted(zip(keys, counts, means, stds), key=lambda c: (order[c[0][0]], c[0][1])):
        sensor, velocity_bin = sensors[k[0]], k[1]
        low, high = bin_bounds_m_s(velocity_bin, bridge.velocity_bin_m_s)
        ref = reference.get(k)
        cells.append(PatternCell(
            sensor_code=sensor.code, group=sensor.sensor_group, velocity_bin=velocity_bin,
            speed_low_m_s=low, speed_high_m_s=high, count=int(n),
            mean_daf=float(mean) if n else None, std_daf=float(std) if n else None,
            baseline_count=ref.count if ref else 0,
            baseline_mean_daf=ref.mean_daf if ref else None,
            baseline_std_daf=ref.std_daf if ref else None,
        ))
    return DafPattern(
        bridge_id=bridge.id, start=start, end=end, vehicle_class=chosen,
        baseline=baseline_ref(session, bridge.active_baseline_id),
        velocity_bin_m_s=bridge.velocity_bin_m_s, cells=cells,
    )


