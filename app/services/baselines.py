"""Healthy baselines: the DAF-velocity pattern of a period, and its activation."""

from __future__ import annotations

from datetime import datetime

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis.damage_index import mean_and_std_from_sums
from app.db.models import Baseline, BaselineBin, Bridge, DamageWindow
from app.db.repositories.baselines import (
    class_counts,
    count_passages,
    daf_sums_by_cell,
    replace_bins,
)
from app.errors import Conflict, InvalidInput, field_error
from app.services.damage_index import refresh_windows


def _bins_for_period(
    session: Session, bridge: Bridge, baseline: Baseline, include_multiple_presence: bool
) -> list[BaselineBin]:
    sums = daf_sums_by_cell(
        session, bridge.id, baseline.period_start, baseline.period_end,
        baseline.vehicle_class, include_multiple_presence,
    )
    if not sums:
        return []
    sensor_ids, velocity_bins, counts, totals, totals_sq = (np.array(c) for c in zip(*sums))
    means, stds = mean_and_std_from_sums(counts, totals, totals_sq)
    return [
        BaselineBin(
            baseline_id=baseline.id, sensor_id=int(s), velocity_bin=int(b), count=int(n),
            mean_daf=float(m), std_daf=float(sd),
        )
        for s, b, n, m, sd in zip(sensor_ids, velocity_bins, counts, means, stds)
    ]


def _choose_class(
    session: Session, bridge: Bridge, start: datetime, end: datetime,
    vehicle_class: str | None, include_multiple_presence: bool,
) -> str:
    counts = class_counts(session, bridge.id, start, end, include_multiple_presence)
    if not counts:
        raise InvalidInput(
            "The period holds no processed passage: a baseline needs processed passages.",
            errors=[field_error(["body", "start"], "no processed passage in [start, end)", "empty_period")],
        )
    if vehicle_class is None:
        return counts[0][0]
    if vehicle_class not in dict(counts):
        found = ", ".join(f"{name} ({n})" for name, n in counts)
        raise InvalidInput(
            f"No processed passage of class {vehicle_class!r} in the period; found: {found}.",
            errors=[field_error(["body", "vehicle_class"], "no passage of this class in the period", "empty_class")],
        )
    return vehicle_class


def create_baseline(
    session: Session,
    bridge: Bridge,
    *,
    name: str,
    start: datetime,
    end: datetime,
    vehicle_class: str | None,
    activate: bool,
    include_multiple_presence: bool,
    now: datetime,
) -> Baseline:
    """Build (and optionally activate) a baseline from the processed passages in [start, end)."""
    if not start < end:
        raise InvalidInput(
            "start must be before end.",
            errors=[field_error(["body", "end"], "end must be after start", "period_order")],
        )
    existing = session.scalar(
        select(Baseline.id).where(Baseline.bridge_id == bridge.id, Baseline.name == name)
    )
    if existing is not None:
        raise Conflict(
            f"Bridge {bridge.id} already has a baseline named {name!r} (id {existing}).",
            existing_id=existing,
        )
    chosen = _choose_class(session, bridge, start, end, vehicle_class, include_multiple_presence)
    baseline = Baseline(
        bridge_id=bridge.id, name=name, period_start=start, period_end=end,
        vehicle_class=chosen, created_at=now,
        n_passages=count_passages(session, bridge.id, start, end, chosen, include_multiple_presence),
    )
    session.add(baseline)
    session.flush()
    session.add_all(_bins_for_period(session, bridge, baseline, include_multiple_presence))
    session.flush()
    if activate:
        activate_baseline(session, bridge, baseline, now)
    return baseline


def rebuild_bins(
    session: Session, bridge: Bridge, baseline: Baseline, include_multiple_presence: bool
) -> None:
    """Recompute a baseline's bins from the current DAF rows (after a re-processing)."""
    bins = _bins_for_period(session, bridge, baseline, include_multiple_presence)
    replace_bins(session, baseline.id, bins)
    baseline.n_passages = count_passages(
        session, bridge.id, baseline.period_start, baseline.period_end,
        baseline.vehicle_class, include_multiple_presence,
    )
    session.flush()


def lock_bridge_windows(session: Session, bridge: Bridge) -> None:
    """Lock the bridge row, then all its windows in key order (the workers' order)."""
    session.execute(select(Bridge.id).where(Bridge.id == bridge.id).with_for_update())
    session.execute(
        select(DamageWindow.window_start)
        .where(DamageWindow.bridge_id == bridge.id)
        .order_by(DamageWindow.window_start)
        .with_for_update()
    ).all()


def activate_baseline(session: Session, bridge: Bridge, baseline: Baseline, now: datetime) -> None:
    """Make ``baseline`` the active one and recompute every stored window's DI."""
    lock_bridge_windows(session, bridge)
    bridge.active_baseline_id = baseline.id
    session.flush()
    refresh_windows(session, bridge, None, now)
