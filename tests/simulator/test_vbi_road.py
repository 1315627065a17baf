"""The road enters the interaction as it should: a sprung mass over a sine road.

On a bridge too stiff to deflect, a mass m on a spring k and dashpot c driven by a
road z = A sin(2 pi x / L) at speed v is a base-excited oscillator. In steady state
the dynamic wheel force is m times the body acceleration, with amplitude

    m w^2 A sqrt(k^2 + (c w)^2) / sqrt((k - m w^2)^2 + (c w)^2),   w = 2 pi v / L,

and the force peaks where the body's acceleration does, a known phase after the crest.
"""

import numpy as np
import pytest

from simulator.bridge.beam import SimplySupportedBeam
from simulator.road import RoadProfile
from simulator.sensors import Sensor
from simulator.vbi import ModalSolver, simulate_crossing
from simulator.vehicles.simple import sprung_mass

MASS_KG, K_N_M, C_NS_M = 5750.0, 1595e3, 20e3
AMPLITUDE_M, WAVELENGTH_M, SPEED_M_S = 0.002, 5.0, 20.0
SPAN_M = 25.0


def closed_form_force_amplitude_n() -> float:
    w = 2 * np.pi * SPEED_M_S / WAVELENGTH_M
    ratio = np.hypot(K_N_M, C_NS_M * w) / np.hypot(K_N_M - MASS_KG * w**2, C_NS_M * w)
    return MASS_KG * w**2 * AMPLITUDE_M * ratio


@pytest.fixture(scope="module")
def crossing():
    x = np.arange(-150.0, SPAN_M + 50.0, 0.01)
    road = RoadProfile(x, AMPLITUDE_M * np.sin(2 * np.pi * x / WAVELENGTH_M), "measured", None)
    rigid = SimplySupportedBeam(SPAN_M, 1e16, 18358.0, n_elements=20)
    solver = ModalSolver(rigid, [Sensor("mid", SPAN_M / 2, 0.0)], n_modes=4)
    vehicle = sprung_mass(MASS_KG, K_N_M, C_NS_M)
    return simulate_crossing(solver, vehicle, SPEED_M_S, road, approach_m=100.0), vehicle


def test_wheel_force_amplitude_matches_the_base_excited_oscillator(crossing):
    result, vehicle = crossing
    dynamic = result.wheel_force_n[0] - vehicle.static_wheel_load_n[0]
    amplitude = 0.5 * (dynamic.max() - dynamic.min())
    assert amplitude == pytest.approx(closed_form_force_amplitude_n(), rel=0.01)


def test_wheel_force_follows_the_road_in_phase(crossing):
    # Fit F = a sin(kx) + b cos(kx) over the record: the phase of the force relative to
    # the road is fixed by the oscillator, independent of where the record starts.
    result, _ = crossing
    k = 2 * np.pi / WAVELENGTH_M
    x = result.wheel_x_m[0]
    design = np.column_stack([np.sin(k * x), np.cos(k * x), np.ones_like(x)])
    (a, b, _), *_ = np.linalg.lstsq(design, result.wheel_force_n[0], rcond=None)
    w = 2 * np.pi * SPEED_M_S / WAVELENGTH_M
    transfer = -MASS_KG * w**2 * (K_N_M + 1j * C_NS_M * w) / (K_N_M - MASS_KG * w**2 + 1j * C_NS_M * w)
    # F = Re{transfer * A e^{i k x}} up to the phase convention: a + i b relates to -i*transfer*A.
    expected = -1j * transfer * AMPLITUDE_M
    measured = b - 1j * a  # F = a sin + b cos = Re{(b - i a) e^{i k x}}
    assert abs(measured) == pytest.approx(abs(expected), rel=0.01)
    assert np.angle(measured / expected) == pytest.approx(0.0, abs=0.03)
