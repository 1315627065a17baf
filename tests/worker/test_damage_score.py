"""The calibrated damage score as stored by the worker, against a recomputation from DAF rows."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import select

from app.analysis.damage_score import false_alarm_probability, score_threshold
from app.db.engine import unit_of_work
from app.db.models import Baseline, Bridge, DamageWindow
from app.db.repositories.baselines import baseline_bin_arrays
from app.db.repositories.windows import accumulator_arrays
from app.services.baselines import SCORE_PSEUDO_WINDOWS
from app.services.damage_index import DiRules, SensorLayout, compute_scores, window_cells
from app.services.windows import window_bounds
from app.worker.loop import Worker
from tests.factories import T0, build_active_baseline, fleet, make_bridge
from tests.scratch import score_from_scratch
from tests.worker.test_worker import settings_for

DAY = timedelta(days=1)


def _build(factory, database_url: str) -> int:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        fleet(session, bridge, 120, T0, DAY * 3 / 120, prefix="healthy", seed=1)
        fleet(session, bridge, 40, T0 + 3 * DAY, DAY / 40, prefix="still-healthy", seed=2)
        fleet(session, bridge, 40, T0 + 4 * DAY, DAY / 40, prefix="damaged", seed=3, damage=0.5)
        bridge_id = bridge.id
    assert Worker(factory, settings_for(database_url)).drain() == 200
    with unit_of_work(factory) as session:
        build_active_baseline(session, session.get(Bridge, bridge_id), T0, T0 + 3 * DAY)
    return bridge_id


def _stored(session, bridge_id: int) -> dict:
    return {
        w.window_start: w
        for w in session.scalars(select(DamageWindow).where(DamageWindow.bridge_id == bridge_id))
    }


def test_stored_score_equals_scratch_and_separates_damage(factory, database_url: str) -> None:
    bridge_id = _build(factory, database_url)
    with unit_of_work(factory) as session:
        bridge = session.get(Bridge, bridge_id)
        baseline = session.get(Baseline, bridge.active_baseline_id)
        scratch = score_from_scratch(session, bridge, baseline.id)
        calibration = scratch.pop("calibration")
        # The stored calibration is the one redone from the members' DAF rows.
        assert baseline.score_passages_per_window == 40 == calibration.passages_per_window
        assert baseline.score_n_pseudo_windows == SCORE_PSEUDO_WINDOWS == 2000
        assert baseline.score_mean_z2 == pytest.approx(calibration.mean_z2, rel=1e-9)
        assert baseline.score_dispersion == pytest.approx(calibration.dispersion, rel=1e-9)
        assert baseline.score_third_cumulant == pytest.approx(calibration.third_cumulant, rel=1e-9)
        assert baseline.score_tail_guard == pytest.approx(calibration.tail_guard, rel=1e-9)
        assert baseline.score_tail_guard >= 1.0
        windows = _stored(session, bridge_id)
        assert set(scratch) == set(windows)
        for start, window in windows.items():
            overall, by_group, floor = scratch[start]
            assert window.damage_score_n_cells == overall.n_cells > 0
            assert window.damage_score == pytest.approx(overall.score, rel=1e-9, abs=1e-12)
            assert window.damage_score_p_value == pytest.approx(overall.p_value, rel=1e-9, abs=1e-300)
            assert window.di_noise_floor_percent == pytest.approx(floor, rel=1e-9)
            for group, value in by_group.items():
                assert window.damage_score_by_group[group] == pytest.approx(value.score, rel=1e-9)
        # The noise floor averages over exactly the cells equation (10) used.
        starts = sorted(windows)
        bins = baseline_bin_arrays(session, baseline.id)
        layout = SensorLayout.of(bridge)
        scores = compute_scores(
            layout,
            DiRules(bridge.min_passages_per_bin, bridge.min_dynamic_increment, bridge.window_s),
            bins,
            window_cells(layout, starts, accumulator_arrays(session, bridge_id, bins.vehicle_class, starts)),
        )
        assert scores.n_di_cells == [windows[s].n_cells for s in starts]
        healthy = windows[window_bounds(T0 + 3 * DAY, 86400)[0]]
        damaged = windows[window_bounds(T0 + 4 * DAY, 86400)[0]]
        threshold = score_threshold(false_alarm_probability(bridge.window_s, 1.0))
        assert healthy.damage_score < threshold
        assert damaged.damage_score > threshold + 3
        # The damaged window's raw DI stands far above its noise floor; the healthy one's does not.
        assert damaged.di_percent > 3 * damaged.di_noise_floor_percent
        assert healthy.di_percent < 3 * healthy.di_noise_floor_percent


def test_reprocess_gives_the_same_score_and_calibration(factory, database_url: str) -> None:
    from app.worker.reprocess import reprocess_bridge

    bridge_id = _build(factory, database_url)
    with unit_of_work(factory) as session:
        before = {
            s: (w.damage_score, w.di_noise_floor_percent) for s, w in _stored(session, bridge_id).items()
        }
        baseline = session.scalar(select(Baseline).where(Baseline.bridge_id == bridge_id))
        calibration = (baseline.score_mean_z2, baseline.score_dispersion)
    report = reprocess_bridge(factory, settings_for(database_url), bridge_id, progress=False)
    assert report.ok
    with unit_of_work(factory) as session:
        after = {
            s: (w.damage_score, w.di_noise_floor_percent) for s, w in _stored(session, bridge_id).items()
        }
        baseline = session.scalar(select(Baseline).where(Baseline.bridge_id == bridge_id))
        assert (baseline.score_mean_z2, baseline.score_dispersion) == pytest.approx(calibration, rel=1e-9)
    assert after.keys() == before.keys()
    for start, (score, floor) in before.items():
        assert after[start][0] == pytest.approx(score, rel=1e-9)
        assert after[start][1] == pytest.approx(floor, rel=1e-9)
