"""An independent path to the DI: straight from processed passages' DAF rows.

The worker keeps running sums per window cell; this recomputes each window from
scratch, without the accumulators, so tests can check that both agree.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis.damage_index import damage_index
from app.db.models import Baseline, BaselineBin, Bridge, Passage, PassageDaf
from app.services.windows import window_bounds


def di_from_scratch(session: Session, bridge: Bridge, baseline_id: int) -> dict:
    """DI per window straight from the processed passages' DAF rows (no accumulators)."""
    baseline = session.get(Baseline, baseline_id)
    bins = {
        (b.sensor_id, b.velocity_bin): (b.mean_daf, b.count)
        for b in session.scalars(select(BaselineBin).where(BaselineBin.baseline_id == baseline_id))
    }
    rows = session.execute(
        select(Passage.measured_at, Passage.velocity_bin, PassageDaf.sensor_id, PassageDaf.daf)
        .join(PassageDaf, PassageDaf.passage_id == Passage.id)
        .where(
            Passage.bridge_id == bridge.id,
            Passage.status == "processed",
            Passage.vehicle_class == baseline.vehicle_class,
            Passage.multiple_presence.is_(False),
            PassageDaf.daf.is_not(None),
        )
    ).all()
    values: dict = defaultdict(lambda: defaultdict(list))
    for measured_at, velocity_bin, sensor_id, daf in rows:
        values[window_bounds(measured_at, bridge.window_s)[0]][(sensor_id, velocity_bin)].append(daf)
    sensor_ids = [s.id for s in bridge.sensors]
    result = {}
    for window_start, cells in values.items():
        all_bins = sorted({b for _, b in cells} | {b for _, b in bins})
        shape = (len(sensor_ids), len(all_bins))
        w_mean, w_count = np.full(shape, np.nan), np.zeros(shape, int)
        b_mean, b_count = np.full(shape, np.nan), np.zeros(shape, int)
        for i, sid in enumerate(sensor_ids):
            for j, vb in enumerate(all_bins):
                if (sid, vb) in cells:
                    w_mean[i, j], w_count[i, j] = np.mean(cells[(sid, vb)]), len(cells[(sid, vb)])
                if (sid, vb) in bins:
                    b_mean[i, j], b_count[i, j] = bins[(sid, vb)]
        result[window_start] = damage_index(
            w_mean,
            w_count,
            b_mean,
            b_count,
            [s.sensor_group for s in bridge.sensors],
            min_passages_per_bin=bridge.min_passages_per_bin,
            min_dynamic_increment=bridge.min_dynamic_increment,
        )
    return result


def score_from_scratch(session: Session, bridge: Bridge, baseline_id: int) -> dict:
    """Damage score, calibration and DI noise floor per window, straight from DAF rows.

    The baseline's cell statistics are recomputed from its members' DAF rows with numpy
    (not read from its bins), the calibration is redone on the same rows, and each window's
    cells come from its passages' DAF rows (not the accumulators).
    Returns ``{window_start: (overall, by_group, noise_floor_percent)}`` and the calibration
    under the key ``"calibration"``.
    """
    from app.analysis.damage_score import (
        calibrate_score,
        damage_score,
        di_noise_floor_percent,
        false_alarm_probability,
        pooled_residual_sd,
    )
    from app.db.models import BaselineMember

    baseline = session.get(Baseline, baseline_id)
    sensor_ids = [s.id for s in bridge.sensors]
    member_rows = session.execute(
        select(Passage.id, Passage.velocity_bin, PassageDaf.sensor_id, PassageDaf.daf)
        .join(PassageDaf, PassageDaf.passage_id == Passage.id)
        .join(BaselineMember, BaselineMember.passage_id == Passage.id)
        .where(BaselineMember.baseline_id == baseline_id, PassageDaf.daf.is_not(None))
    ).all()
    by_passage: dict = {}
    for pid, vb, sid, daf in member_rows:
        by_passage.setdefault(pid, [vb, {}])[1][sid] = daf
    pids = sorted(by_passage)
    daf_matrix = np.array([[by_passage[p][1].get(s, np.nan) for s in sensor_ids] for p in pids])
    member_bins = np.array([by_passage[p][0] for p in pids])
    period_s = (baseline.period_end - baseline.period_start).total_seconds()
    m = max(1, round(len(pids) * min(bridge.window_s, period_s) / period_s))
    from app.services.baselines import SCORE_CALIBRATION_SEED, SCORE_PSEUDO_WINDOWS

    calibration = calibrate_score(
        daf_matrix,
        member_bins,
        m,
        n_pseudo_windows=SCORE_PSEUDO_WINDOWS,
        seed=SCORE_CALIBRATION_SEED,
        false_alarm_probability_per_window=false_alarm_probability(bridge.window_s),
    )
    calibration = dataclasses.replace(calibration, passages_per_window=m)

    rows = session.execute(
        select(Passage.measured_at, Passage.velocity_bin, PassageDaf.sensor_id, PassageDaf.daf)
        .join(PassageDaf, PassageDaf.passage_id == Passage.id)
        .where(
            Passage.bridge_id == bridge.id,
            Passage.status == "processed",
            Passage.vehicle_class == baseline.vehicle_class,
            Passage.multiple_presence.is_(False),
            PassageDaf.daf.is_not(None),
        )
    ).all()
    values: dict = defaultdict(lambda: defaultdict(list))
    for measured_at, velocity_bin, sensor_id, daf in rows:
        values[window_bounds(measured_at, bridge.window_s)[0]][(sensor_id, velocity_bin)].append(daf)
    base_bins = sorted(set(member_bins.tolist()))
    result: dict = {"calibration": calibration}
    groups = [s.sensor_group for s in bridge.sensors]
    for window_start, cells in values.items():
        all_bins = sorted({b for _, b in cells} | set(base_bins))
        shape = (len(sensor_ids), len(all_bins))
        w_mean, w_count = np.full(shape, np.nan), np.zeros(shape)
        b_mean, b_count, b_std = np.full(shape, np.nan), np.zeros(shape), np.full(shape, np.nan)
        for i, sid in enumerate(sensor_ids):
            for j, vb in enumerate(all_bins):
                if (sid, vb) in cells:
                    w_mean[i, j], w_count[i, j] = np.mean(cells[(sid, vb)]), len(cells[(sid, vb)])
                column = daf_matrix[member_bins == vb, i]
                column = column[np.isfinite(column)]
                if len(column):
                    b_mean[i, j], b_count[i, j] = column.mean(), len(column)
                    b_std[i, j] = column.std(ddof=1) if len(column) > 1 else 0.0
        sd = pooled_residual_sd(b_count, b_std)
        overall, by_group = damage_score(w_count, w_mean, b_count, b_mean, sd, groups, calibration)
        increment = np.abs(b_mean - 1.0)
        mpb = bridge.min_passages_per_bin
        used = (
            (b_count >= mpb)
            & (increment >= bridge.min_dynamic_increment)
            & (increment > 0)
            & (w_count >= mpb)
            & np.isfinite(w_mean)
        )
        floor = di_noise_floor_percent(w_count, b_count, b_mean, sd, used)
        result[window_start] = (overall, by_group, floor)
    return result
