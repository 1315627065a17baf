"""Modal superposition (default modes) against the direct full-DOF Newmark solution.

The paper crossing (``paper_healthy_20ms``): 3078-DOF plate, 5-axle truck centred
at y = 2.25 m, class A road, 20 m/s, 15 gauges. Both solvers run the same uncoupled
iteration; the strain histories must agree within 1 % of the peak.
"""

import numpy as np
import pytest

from simulator import scenario as scen
from simulator.bridge.plate import PlateModel
from simulator.sensors import paper_sensors
from simulator.vbi import DEFAULT_N_MODES, DirectSolver, ModalSolver, simulate_crossing
from simulator.vehicles import vehicle_by_name


@pytest.fixture(scope="module")
def plate():
    return PlateModel()


@pytest.mark.slow
def test_paper_crossing_modal_matches_direct():
    base = scen.load_scenario("paper_healthy_20ms")
    assert base.n_modes == DEFAULT_N_MODES and base.road.road_class == "A"
    modal_run = scen.build(base)
    direct_run = scen.build(base.with_overrides(solver="direct"))
    assert isinstance(direct_run.solver, DirectSolver)
    modal, direct = modal_run.run(), direct_run.run()
    assert modal.iterations >= 2
    assert modal.strain_microstrain.shape == direct.strain_microstrain.shape == (15, modal.time_s.size)
    peak = np.abs(direct.strain_microstrain).max()
    assert np.abs(modal.strain_microstrain - direct.strain_microstrain).max() < 0.01 * peak
    deflection_peak = np.abs(direct.deflection_m).max()
    assert np.abs(modal.deflection_m - direct.deflection_m).max() < 0.01 * deflection_peak


def test_modes_alone_are_not_enough_for_strain(plate):
    # Why the default keeps the static correction: the same modes without it miss
    # the local strain under the wheels by several percent (moving forces, 20 m/s).
    sensors = paper_sensors()
    forces = vehicle_by_name("moving_force")
    basis = plate.modes(DEFAULT_N_MODES)
    corrected = simulate_crossing(ModalSolver(plate, sensors, basis=basis), forces, 20.0)
    bare = simulate_crossing(ModalSolver(plate, sensors, basis=basis, static_correction=False), forces, 20.0)
    peak = np.abs(corrected.strain_microstrain).max()
    assert np.abs(corrected.strain_microstrain - bare.strain_microstrain).max() > 0.03 * peak
