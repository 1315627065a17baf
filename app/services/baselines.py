"""Healthy baselines: the DAF-velocity pattern of a period, and its activation."""

from __future__ import annotations

from datetime import datetime

import numpy as np
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.alerts.indicators import false_alarm_probability_of
from app.analysis.damage_index import mean_and_std_from_sums
from app.analysis.damage_score import calibrate_score
from app.db.models import Baseline, BaselineBin, Bridge
from app.db.repositories.baselines import (
    ScoreCalibrationRow,
    add_members,
    baseline_named,
    class_counts,
    count_members,
    member_daf_matrix,
    member_daf_sums,
    replace_bins,
    store_calibration,
    unfinished_in_period,
)
from app.db.repositories.windows import lock_bridge_and_windows
from app.errors import Conflict, ExistingResource, InvalidInput, field_error
from app.services.damage_index import DiRules, SensorLayout, binned_members, recompute_windows

#: A period still being processed settles within a few worker polls.
UNSETTLED_RETRY_AFTER_S = 5
#: Healthy pseudo-windows drawn from a baseline's members to calibrate the damage score.
SCORE_PSEUDO_WINDOWS = 2000
#: Fixed, so that building or rebuilding a baseline gives the same calibration every time.
SCORE_CALIBRATION_SEED = 20261215


def _bins_for(session: Session, baseline: Baseline) -> list[BaselineBin]:
    sums = member_daf_sums(session, baseline.id)
    if not sums:
        return []
    sensor_ids, velocity_bins, counts, totals, totals_sq = (np.array(c) for c in zip(*sums, strict=True))
    means, stds = mean_and_std_from_sums(counts, totals, totals_sq)
    return [
        BaselineBin(
            baseline_id=baseline.id,
            sensor_id=int(s),
            velocity_bin=int(b),
            count=int(n),
            mean_daf=float(m),
            std_daf=float(sd),
        )
        for s, b, n, m, sd in zip(sensor_ids, velocity_bins, counts, means, stds, strict=True)
    ]


def passages_per_window(n_passages: int, window_s: float, start: datetime, end: datetime) -> int:
    """The baseline's passages per window of the bridge's length: ``n * window_s / period``, >= 1.

    At most half the baseline, since each pseudo-window needs the rest as its baseline; the
    calibrated moments are per cell, so a pseudo-window smaller than the bridge's windows
    still measures them (a baseline shorter than two windows is then calibrated at all).

    >>> from datetime import UTC
    >>> passages_per_window(120, 86_400, datetime(2026, 1, 1, tzinfo=UTC), datetime(2026, 1, 4, tzinfo=UTC))
    40
    >>> passages_per_window(240, 300, datetime(2026, 1, 1, tzinfo=UTC), datetime(2026, 1, 1, 0, 2, tzinfo=UTC))
    120
    """
    period_s = (end - start).total_seconds()
    per_window = round(n_passages * min(window_s, period_s) / period_s)
    return max(1, min(per_window, n_passages // 2))


def calibrate(session: Session, bridge: Bridge, baseline: Baseline) -> None:
    """Measure the damage score's healthy moments on the baseline's members and store them.

    Pseudo-windows of the bridge's usual size (`passages_per_window`) are drawn from the
    members, the rest standing as their baseline (`calibrate_score`); the seed is fixed, so a
    rebuild from the same DAF rows stores the same calibration. One query and the pseudo-windows
    in numpy batches (``bench/bench_score.py`` times it; the module docstring of
    `app.analysis.damage_score` says why 2000). A bridge with ``temperature_bin_width_c`` is
    calibrated on (velocity x temperature) cells, each by its own sd, from its single-truck
    members with a temperature (`app.analysis.temperature_bins`): the cells its windows'
    scores compare (`app.services.damage_index.load_bins`).
    """
    members = member_daf_matrix(session, baseline.id, [s.id for s in bridge.sensors])
    width = bridge.temperature_bin_width_c
    daf, cells = (members.daf, members.velocity_bin) if width is None else binned_members(members, width)
    m = passages_per_window(len(daf), bridge.window_s, baseline.period_start, baseline.period_end)
    result = calibrate_score(
        daf,
        cells,
        m,
        n_pseudo_windows=SCORE_PSEUDO_WINDOWS,
        seed=SCORE_CALIBRATION_SEED,
        per_cell_sd=width is not None,
        false_alarm_probability_per_window=false_alarm_probability_of(baseline, bridge.window_s),
    )
    store_calibration(
        session,
        baseline,
        ScoreCalibrationRow(
            result.mean_z2,
            result.dispersion,
            result.n_pseudo_windows,
            m,
            result.third_cumulant,
            result.tail_guard,
            width,
        ),
    )


def _choose_class(
    session: Session,
    bridge: Bridge,
    start: datetime,
    end: datetime,
    vehicle_class: str | None,
    include_multiple_presence: bool,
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
            f"No processed passage of the requested class in the period; found: {found}.",
            errors=[
                field_error(
                    ["body", "vehicle_class"], "no passage of this class in the period", "empty_class"
                )
            ],
        )
    return vehicle_class


def is_same_request(baseline: Baseline, start: datetime, end: datetime, vehicle_class: str | None) -> bool:
    """Whether a request names this baseline again (a client's retry), not a new one."""
    return (
        baseline.period_start == start
        and baseline.period_end == end
        and vehicle_class in (None, baseline.vehicle_class)
    )


def _name_taken(bridge_id: int, existing_id: int) -> Conflict:
    return Conflict(
        f"Bridge {bridge_id} already has a different baseline of that name (id {existing_id}).",
        existing=ExistingResource("baseline", existing_id, bridge_id),
    )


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
) -> tuple[Baseline, bool]:
    """Build (and optionally activate) a baseline from the processed passages in [start, end).

    Returns the baseline and whether it is new; the same request again returns the
    stored one. A period with passages still waiting for the worker is refused: the
    baseline would silently miss them.
    """
    if not start < end:
        raise InvalidInput(
            "start must be before end.",
            errors=[field_error(["body", "end"], "end must be after start", "period_order")],
        )
    existing = baseline_named(session, bridge.id, name)
    if existing is not None:
        if not is_same_request(existing, start, end, vehicle_class):
            raise _name_taken(bridge.id, existing.id)
        if activate and bridge.active_baseline_id != existing.id:
            activate_baseline(session, bridge, existing, now)
        return existing, False
    waiting = unfinished_in_period(session, bridge.id, start, end)
    if waiting:
        raise Conflict(
            f"{waiting} passage(s) of the period are still waiting to be processed; "
            "build the baseline once they are (the bridge's passages with status queued, processing "
            "or awaiting_f1).",
            retry_after_s=UNSETTLED_RETRY_AFTER_S,
            unprocessed=waiting,
        )
    chosen = _choose_class(session, bridge, start, end, vehicle_class, include_multiple_presence)
    baseline = Baseline(
        bridge_id=bridge.id,
        name=name,
        period_start=start,
        period_end=end,
        vehicle_class=chosen,
        created_at=now,
        n_passages=0,
    )
    try:
        with session.begin_nested():  # a concurrent request may take the name first
            session.add(baseline)
            session.flush()
    except IntegrityError:
        raced = baseline_named(session, bridge.id, name)
        if raced is None:
            raise
        if not is_same_request(raced, start, end, vehicle_class):
            raise _name_taken(bridge.id, raced.id) from None
        return raced, False
    baseline.n_passages = add_members(session, baseline, include_multiple_presence)
    session.add_all(_bins_for(session, baseline))
    calibrate(session, bridge, baseline)
    session.flush()
    if activate:
        activate_baseline(session, bridge, baseline, now)
    return baseline, True


def rebuild_bins(session: Session, baseline: Baseline) -> None:
    """Recompute a baseline's bins and score calibration from its members' current DAF rows."""
    replace_bins(session, baseline.id, _bins_for(session, baseline))
    baseline.n_passages = count_members(session, baseline.id)
    bridge = session.get(Bridge, baseline.bridge_id)
    if bridge is not None:
        calibrate(session, bridge, baseline)
    session.flush()


def activate_baseline(session: Session, bridge: Bridge, baseline: Baseline, now: datetime) -> None:
    """Make ``baseline`` the active one and recompute every stored window's DI.

    Three queries after the locks (bins, the accumulators of the baseline's class, one
    bulk UPDATE of the windows), whatever the number of windows.
    """
    window_starts = lock_bridge_and_windows(session, bridge.id)
    bridge.active_baseline_id = baseline.id
    session.flush()
    recompute_windows(
        session,
        bridge.id,
        SensorLayout.of(bridge),
        DiRules(bridge.min_passages_per_bin, bridge.min_dynamic_increment, bridge.window_s),
        baseline.id,
        window_starts,
        now,
    )
