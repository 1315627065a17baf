"""The study's engine (superposition, temperature scaling, DAF as the service computes it) and a reduced run."""

import dataclasses

import numpy as np
import pytest

from app.analysis.passage import analyse_passage
from app.analysis.prefilter import lowpass_zero_phase
from app.analysis.static_estimate import filter_span_samples
from simulator import scenario as scen
from simulator import vbi
from simulator.study import StudyConfig, format_markdown, format_result, run_study
from simulator.study.config import HEALTHY
from simulator.study.engine import passage_dafs, simulate_passages, state_scenario, stiffness_scaled_solver
from simulator.traffic import draw_traffic


def _one(kind=0, delay=0.0, n=1):
    d = draw_traffic(np.random.default_rng(3), 1, n)
    return dataclasses.replace(
        d,
        second_kind=np.full(n, kind),
        second_delay_s=np.full(n, delay),
    )


def test_multiple_presence_is_the_sum_of_two_shifted_crossings():
    """Linearity: the record of two trucks = first crossing + second crossing shifted by the delay."""
    draws = _one(kind=2, delay=0.8)
    both = simulate_passages(HEALTHY, draws)[0].strain_microstrain.astype(float)
    first = simulate_passages(HEALTHY, dataclasses.replace(draws, second_kind=np.zeros(1, dtype=int)))[0]
    second_draws = dataclasses.replace(
        draws,
        speed_m_s=draws.second_speed_m_s,
        payload_factor=draws.second_payload_factor,
        lateral_offset_m=draws.second_lateral_offset_m + 4.5,
        second_kind=np.zeros(1, dtype=int),
    )
    second = simulate_passages(HEALTHY, second_draws)[0].strain_microstrain.astype(float)
    expected = np.zeros_like(both)
    a = first.strain_microstrain.astype(float)
    expected[:, : a.shape[1]] += a
    expected[:, 800 : 800 + second.shape[1]] += second
    np.testing.assert_allclose(both, expected, atol=1e-4 * np.abs(both).max())
    assert both.shape[1] == max(a.shape[1], 800 + second.shape[1])


def test_temperature_scaling_f1_sqrt_e_and_static_strain_one_over_e():
    built = scen.build(state_scenario(HEALTHY))
    scaled = stiffness_scaled_solver(built.solver, 0.95)
    np.testing.assert_allclose(scaled.basis.frequencies_hz, built.solver.basis.frequencies_hz * np.sqrt(0.95))
    # A crawling constant force: the response is static, so strain scales as 1 / E.
    from simulator.vehicles import vehicle_by_name

    force = vehicle_by_name("moving_force")
    slow = vbi.simulate_crossing(built.solver, force, 1.0, None, dt_s=0.01)
    slow_scaled = vbi.simulate_crossing(scaled, force, 1.0, None, dt_s=0.01)
    ratio = slow_scaled.strain_microstrain.max(axis=1) / slow.strain_microstrain.max(axis=1)
    np.testing.assert_allclose(ratio, 1.0 / 0.95, rtol=2e-3)


def test_passage_dafs_equal_the_service_analysis_of_the_filtered_record():
    record = simulate_passages(HEALTHY, _one())[0]
    span = filter_span_samples(1000.0, 4.2401)
    rng = np.random.default_rng(0)
    got = passage_dafs(
        record,
        noise_relative_to_peak=0.0,
        n_noise=2,
        cutoffs_hz=(None, 20.0),
        span_samples=span,
        sampling_rate_hz=1000.0,
        rng=rng,
    )
    for c, cutoff in enumerate((None, 20.0)):
        strain = lowpass_zero_phase(record.strain_microstrain, 1000.0, cutoff)
        ref = analyse_passage(strain, 1000.0, 4.2401, record.speed_m_s, 0.3, record.axle_spacings_m)
        np.testing.assert_allclose(got[0, c], ref.daf, rtol=1e-12)


@pytest.fixture(scope="module")
def reduced():
    cfg = StudyConfig.quick(
        days_baseline=4,
        trucks_per_day=60,
        healthy_windows=60,
        damaged_windows=20,
        n_crossings=40,
        n_noise=3,
        window_days=(1, 2),
        workers=1,
        pseudo_windows=200,
    )
    return run_study(cfg, progress_enabled=False)


def test_reduced_study_runs_and_reports_every_figure(reduced):
    text = format_result(reduced)
    assert "reference" in text and "confounded, across seasons" in text
    md = format_markdown(reduced, "# title\n")
    assert md.startswith("# title") and "| statistic |" in md
    stats = {(h.scenario, h.statistic) for h in reduced.healthy}
    assert ("reference", "DI") in stats and ("confounded, same season", "score_T") in stats
    assert {("confounded, across seasons", "score_Tb"), ("confounded, across seasons", "score_Tp")} <= stats
    # Across seasons the plain score alarms on every healthy window; in temperature bins it does
    # not (a tiny run: rough figures, so only far apart).
    across = {
        r.statistic: r
        for r in reduced.healthy
        if r.scenario == "confounded, across seasons" and r.window_days == 1
    }
    assert across["score"].mean > 5.0 and abs(across["score_Tb"].mean) < 2.0
    # Damage lowers f1; 30 % full-through most.
    assert reduced.f1_hz["full_through_30"] < reduced.f1_hz["full_through_10"] < reduced.f1_hz["healthy"]
    # The score's healthy distribution is near N(0, 1) even in a tiny run, shifted down by the guard
    # (a 240-passage baseline's own sampling error is large); 30 % full-through is far out.
    h = [
        r
        for r in reduced.healthy
        if r.scenario == "reference" and r.statistic == "score" and r.window_days == 1
    ]
    assert all(-2.0 < r.mean < 1.2 and 0.5 < r.sd < 1.6 for r in h)
    d = [
        r
        for r in reduced.detection
        if r.scenario == "reference" and r.state == "full_through_30" and r.statistic == "score"
    ]
    assert d and all(r.p_detect > 0.9 for r in d)


def test_reduced_study_reports_f1_beside_the_score(reduced):
    """Window f1 from the passages' tails matches the modal analysis; a 5 % drop is detected."""
    healthy = [r for r in reduced.healthy if r.scenario == "reference" and r.statistic == "f1"]
    assert {r.window_days for r in healthy} == {1, 2} and {r.cutoff for r in healthy} == {"10 Hz"}
    for r in healthy:
        assert abs(r.mean / 4.2401 - 1.0) < 0.002
        assert 0.0 < r.sd < 0.001 * r.mean  # issue 12: daily standard error <= 0.1 %
        assert r.threshold < r.mean  # an alarm is a drop
    d = [
        r
        for r in reduced.detection
        if r.scenario == "reference" and r.state == "full_through_30" and r.statistic == "f1"
    ]
    assert d and all(r.p_detect > 0.9 and abs(r.mean / 4.0179 - 1.0) < 0.002 for r in d)
    # Across seasons the plain f1 moves with temperature; compensated, it stays near 4.2401 Hz.
    across = [
        r
        for r in reduced.healthy
        if r.scenario == "confounded, across seasons" and r.statistic in ("f1", "f1_T") and r.window_days == 1
    ]
    by_name = {r.statistic: r for r in across}
    assert by_name["f1"].mean < 4.2401 * 0.995
    assert abs(by_name["f1_T"].mean / 4.2401 - 1.0) < 0.002


def test_window_f1_is_the_inverse_variance_mean_of_f1_window():
    from app.analysis.f1_window import f1_from_sums, f1_sums
    from simulator.study.run import _f1_window_means

    values = np.array([4.20, 4.25, 4.22, 0.0])
    weights = 1.0 / np.array([0.01, 0.02, 0.04, np.inf]) ** 2
    index = np.array([[0, 1, 2, 3], [1, 1, -1, 3], [3, 3, -1, -1]])
    got = _f1_window_means(index, values, weights)
    expected, _ = f1_from_sums(f1_sums([4.20, 4.25, 4.22], [0.01, 0.02, 0.04]))
    assert got[0] == pytest.approx(expected, rel=1e-12)
    assert got[1] == pytest.approx(4.25, rel=1e-12) and np.isnan(got[2])


def test_records_carry_a_free_vibration_tail_that_gives_the_modal_f1():
    from app.analysis.f1 import estimate_f1, tail_start_index
    from simulator.study.engine import SPAN_M, TAIL_S

    record = simulate_passages(HEALTHY, _one())[0]
    assert record.tail_samples == round(TAIL_S * 1000.0)
    start = tail_start_index(1000.0, record.speed_m_s, record.axle_spacings_m, SPAN_M)
    estimate = estimate_f1(record.strain_microstrain, 1000.0, start)
    assert estimate.f1_hz == pytest.approx(4.2401, rel=0.002)


def test_cli_study_json(capsys):
    import json

    from simulator import cli

    code = cli.main(
        [
            "study",
            "--quick",
            "--days-baseline",
            "3",
            "--trucks-per-day",
            "30",
            "--healthy-windows",
            "20",
            "--damaged-windows",
            "10",
            "--n-crossings",
            "20",
            "--workers",
            "1",
            "--json",
            "--quiet",
        ]
    )
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config"]["trucks_per_day"] == 30 and doc["config"]["n_crossings"] == 20
    assert {h["window_days"] for h in doc["healthy"]} == {1, 2, 3, 7}


def _grid_pool(n_t: int, n_vehicles: int, n_noise: int, daf_of_t):
    from simulator.study.run import Pool, TemperatureGrid

    temperatures = np.arange(n_t) * 2.5 - 5.0
    t = np.repeat(temperatures, n_vehicles * n_noise)
    vehicle = np.tile(np.repeat(np.arange(n_vehicles), n_noise), n_t)
    pool = Pool(
        daf=daf_of_t(t, vehicle)[:, None, None],
        speed_m_s=20.0 + vehicle.astype(float),
        temperature_c=t,
        kind=(vehicle >= n_vehicles - 1).astype(np.int64),
        detected=np.zeros(t.size, dtype=bool),
        f1_hz=4.2 - 0.006 * t,
        f1_se_hz=np.full(t.size, 0.01),
    )
    return pool, TemperatureGrid(temperatures, n_vehicles - 1, 1, n_noise, 0.25)


def test_grid_rows_sit_at_the_nearest_temperature_with_a_vehicle_drawn_apart_from_it():
    pool, grid = _grid_pool(5, 4, 3, lambda t, v: 1.0 + 0.001 * t + 0.01 * v)
    rng = np.random.default_rng(0)
    targets = rng.uniform(-6.0, 6.0, size=20_000)
    rows = grid.rows(rng, targets)
    nearest = grid.temperatures_c[np.argmin(np.abs(targets[:, None] - grid.temperatures_c[None, :]), axis=1)]
    assert np.array_equal(pool.temperature_c[rows], nearest)
    # The vehicle does not depend on the temperature; the two-truck one comes at its share.
    vehicle = np.rint(pool.speed_m_s[rows] - 20.0).astype(int)
    cold, warm = vehicle[targets < 0], vehicle[targets >= 0]
    assert np.bincount(cold, minlength=4) / cold.size == pytest.approx(
        np.bincount(warm, minlength=4) / warm.size, abs=0.02
    )
    assert (pool.kind[rows] > 0).mean() == pytest.approx(0.25, abs=0.01)


def test_refined_pool_interpolates_linearly_and_keeps_the_simulated_temperatures():
    from simulator.study.run import _refined

    pool, grid = _grid_pool(4, 3, 2, lambda t, v: 1.0 + 0.002 * t + 0.01 * v)
    fine, fine_grid = _refined(pool, grid, 5)
    assert fine_grid.temperatures_c.size == 16 and fine.daf.shape[0] == 16 * 3 * 2
    # A DAF linear in temperature is reproduced exactly between and at the simulated points.
    vehicle = np.rint(fine.speed_m_s - 20.0)
    expected = 1.0 + 0.002 * fine.temperature_c + 0.01 * vehicle
    assert fine.daf[:, 0, 0] == pytest.approx(expected, abs=1e-12)
    assert fine.f1_hz == pytest.approx(4.2 - 0.006 * fine.temperature_c, abs=1e-12)
    rows = fine_grid.rows(np.random.default_rng(1), np.array([-5.0, -2.5, 0.0, 2.5]))
    assert np.isin(fine.temperature_c[rows], grid.temperatures_c).all()


def _rows_of(i: int):
    return [f"healthy {i}"], [f"detection {i}", i * i]


def test_evaluations_give_the_same_rows_in_order_on_one_or_two_processes():
    import functools

    from simulator.study import run

    evaluations = [functools.partial(_rows_of, i) for i in range(5)]
    one = run._run_evaluations(evaluations, workers=1)
    two = run._run_evaluations(evaluations, workers=2)
    assert one == two == [_rows_of(i) for i in range(5)]
    assert run._EVALUATIONS == []  # nothing left for a later fork to inherit
