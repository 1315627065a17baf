"""A bridge with temperature bins: the stored damage score against one recomputed from DAF rows.

The recomputation groups the passages by (sensor, velocity bin, floor(temperature / width)) as
Python tuples, not through the service's integer cell keys, and scores each window with
`app.analysis.damage_score.damage_score` on those cells, each by its own baseline sd.
"""

from __future__ import annotations

import math
from collections import defaultdict
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select

from app.analysis.damage_score import calibrate_score, damage_score, false_alarm_probability
from app.db.engine import unit_of_work
from app.db.models import Baseline, BaselineMember, Bridge, DamageWindow, Passage, PassageDaf
from app.services.baselines import SCORE_CALIBRATION_SEED, SCORE_PSEUDO_WINDOWS
from app.services.windows import window_bounds
from app.worker.loop import Worker
from tests.factories import T0, build_active_baseline, fleet, make_bridge
from tests.scratch import di_from_scratch
from tests.worker.test_worker import settings_for

DAY = timedelta(days=1)
WIDTH_C = 5.0


def _build(factory, database_url: str) -> int:
    """Three healthy days between 0 and 20 degC (the baseline), a fourth in the same range, a
    fifth at 35 degC, which the baseline never saw, and a sixth processed after the baseline."""
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, temperature_bin_width_c=WIDTH_C)
        baseline_days = fleet(session, bridge, 150, T0, DAY * 3 / 150, prefix="healthy", seed=1)
        for i, p in enumerate(baseline_days):
            p.temperature_c = 10.0 + 9.5 * math.sin(2 * math.pi * i / 50)
        same_range = fleet(session, bridge, 50, T0 + 3 * DAY, DAY / 50, prefix="later", seed=2)
        for i, p in enumerate(same_range):
            p.temperature_c = 10.0 + 9.5 * math.sin(2 * math.pi * i / 25)
        for p in fleet(session, bridge, 20, T0 + 4 * DAY, DAY / 20, prefix="hot", seed=3):
            p.temperature_c = 35.0
        # No temperature: in the DI, not in the temperature-binned score.
        fleet(
            session,
            bridge,
            5,
            T0 + 3 * DAY + timedelta(hours=1),
            timedelta(minutes=7),
            prefix="unknown",
            seed=4,
        )
        bridge_id = bridge.id
    assert Worker(factory, settings_for(database_url)).drain() == 225
    with unit_of_work(factory) as session:
        build_active_baseline(session, session.get(Bridge, bridge_id), T0, T0 + 3 * DAY)
    # A day processed with the baseline active: the worker's own path (its cache of the bins).
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        for i, p in enumerate(fleet(session, bridge, 30, T0 + 5 * DAY, DAY / 30, prefix="worker", seed=5)):
            p.temperature_c = 4.0 + 0.4 * i
    assert Worker(factory, settings_for(database_url)).drain() == 30
    return bridge_id


def _cells(rows) -> dict:
    """(window start, sensor id, (velocity bin, temperature bin)) -> DAF values."""
    out: dict = defaultdict(list)
    for measured_at, velocity_bin, temperature_c, sensor_id, daf in rows:
        out[(measured_at, sensor_id, (velocity_bin, math.floor(temperature_c / WIDTH_C)))].append(daf)
    return out


def _rows(session, bridge_id: int, baseline_id: int | None = None):
    stmt = (
        select(
            Passage.measured_at,
            Passage.velocity_bin,
            Passage.temperature_c,
            PassageDaf.sensor_id,
            PassageDaf.daf,
        )
        .join(PassageDaf, PassageDaf.passage_id == Passage.id)
        .where(
            Passage.bridge_id == bridge_id,
            Passage.status == "processed",
            Passage.temperature_c.is_not(None),
            Passage.multiple_presence.is_(False),
            PassageDaf.daf.is_not(None),
        )
    )
    if baseline_id is not None:
        stmt = stmt.join(BaselineMember, BaselineMember.passage_id == Passage.id).where(
            BaselineMember.baseline_id == baseline_id
        )
    return session.execute(stmt).all()


def test_stored_binned_score_equals_a_recomputation_from_daf_rows(factory, database_url: str) -> None:
    bridge_id = _build(factory, database_url)
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        baseline = session.get(Baseline, bridge.active_baseline_id)
        assert baseline.score_temperature_bin_width_c == WIDTH_C
        sensor_ids = [s.id for s in bridge.sensors]
        groups = [s.sensor_group for s in bridge.sensors]

        # The baseline's cells, and a calibration redone on the members with the tuples' own keys.
        members = _rows(session, bridge_id, baseline.id)
        base = _cells([(None, *r[1:]) for r in members])
        by_passage: dict = defaultdict(dict)
        for measured_at, vb, t, sid, daf in members:
            by_passage[(measured_at, vb, math.floor(t / WIDTH_C))][sid] = daf
        keys = sorted({k[2] for k in base})
        passages = sorted(by_passage)
        matrix = np.array([[by_passage[p].get(s, np.nan) for s in sensor_ids] for p in passages])
        key_index = np.array([keys.index((p[1], p[2])) for p in passages])
        calibration = calibrate_score(
            matrix,
            key_index,
            baseline.score_passages_per_window,
            n_pseudo_windows=SCORE_PSEUDO_WINDOWS,
            seed=SCORE_CALIBRATION_SEED,
            per_cell_sd=True,
            false_alarm_probability_per_window=false_alarm_probability(bridge.window_s),
        )
        assert baseline.score_mean_z2 == pytest.approx(calibration.mean_z2, rel=1e-9)
        assert baseline.score_tail_guard == pytest.approx(calibration.tail_guard, rel=1e-9)

        window_rows = [(window_bounds(r[0], bridge.window_s)[0], *r[1:]) for r in _rows(session, bridge_id)]
        windows = {
            w.window_start: w
            for w in session.scalars(select(DamageWindow).where(DamageWindow.bridge_id == bridge_id))
        }
        scored = 0
        for start, window in windows.items():
            cells = {k: v for k, v in _cells(window_rows).items() if k[0] == start}
            all_keys = sorted({k[2] for k in cells} | set(keys))
            shape = (len(sensor_ids), len(all_keys))
            w_count, w_mean = np.zeros(shape), np.full(shape, np.nan)
            b_count, b_mean, b_sd = np.zeros(shape), np.full(shape, np.nan), np.full(shape, np.nan)
            for i, sid in enumerate(sensor_ids):
                for j, key in enumerate(all_keys):
                    if (start, sid, key) in cells:
                        w_count[i, j], w_mean[i, j] = (
                            len(cells[(start, sid, key)]),
                            np.mean(cells[(start, sid, key)]),
                        )
                    if (None, sid, key) in base:
                        values = base[(None, sid, key)]
                        b_count[i, j], b_mean[i, j] = len(values), np.mean(values)
                        b_sd[i, j] = np.std(values, ddof=1) if len(values) > 1 else np.nan
            overall, _ = damage_score(w_count, w_mean, b_count, b_mean, b_sd, groups, calibration)
            assert window.damage_score_n_cells == overall.n_cells
            if overall.n_cells:
                assert window.damage_score == pytest.approx(overall.score, rel=1e-9, abs=1e-12)
                scored += 1
            else:
                assert window.damage_score is None
        assert scored >= 4
        worker_day = windows[window_bounds(T0 + 5 * DAY, bridge.window_s)[0]]
        assert worker_day.damage_score is not None and worker_day.baseline_id == baseline.id

        # The hot day: DI as ever, but no cell the baseline holds, so no score (not an alarm).
        hot = windows[window_bounds(T0 + 4 * DAY, bridge.window_s)[0]]
        assert hot.damage_score is None and hot.damage_score_n_cells == 0
        assert hot.di_percent is not None
        # The DI is the paper's, unaffected by the bins.
        scratch = di_from_scratch(session, bridge, baseline.id)
        for start, window in windows.items():
            assert window.di_percent == pytest.approx(scratch[start].di_percent, rel=1e-9)
