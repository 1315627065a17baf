"""Euler-Bernoulli beam: frequencies, statics and interpolation against closed forms."""

import numpy as np
import pytest

from simulator.bridge.base import BridgeModel
from simulator.bridge.beam import SimplySupportedBeam, rayleigh_coefficients

EI = 3.5e10 * 1.3901
MASS = 18358.0
SPAN = 25.0


@pytest.fixture(scope="module")
def beam():
    return SimplySupportedBeam(SPAN, EI, MASS, n_elements=40)


def test_satisfies_bridge_protocol(beam):
    assert isinstance(beam, BridgeModel)
    assert beam.n_dof == 80 and beam.K.shape == (80, 80)


def test_frequencies_match_closed_form(beam):
    f = beam.modes(6).frequencies_hz
    exact = np.arange(1, 7) ** 2 * np.pi / (2 * SPAN**2) * np.sqrt(EI / MASS)
    np.testing.assert_allclose(f, exact, rtol=1e-4)


def test_modes_are_mass_normalised(beam):
    basis = beam.modes(5)
    np.testing.assert_allclose(basis.shapes.T @ beam.M @ basis.shapes, np.eye(5), atol=1e-10)


def test_static_point_load_deflection_and_strain(beam):
    # Point load P at a = 7 m: w(x) and M(x) of the textbook simply supported beam.
    load_n, a = 1.0e5, 7.0
    b = SPAN - a
    f = beam.displacement_rows(np.array([a])).toarray()[0] * load_n
    u = beam.static_deflection(f)
    x = np.array([3.0, 12.5, 20.0])
    w_exact = np.where(
        x <= a,
        load_n * b * x * (SPAN**2 - b**2 - x**2) / (6 * EI * SPAN),
        load_n * a * (SPAN - x) * (SPAN**2 - a**2 - (SPAN - x) ** 2) / (6 * EI * SPAN),
    )
    np.testing.assert_allclose(beam.displacement_rows(x) @ u, w_exact, rtol=1e-9)
    moment = np.where(x <= a, load_n * b * x / SPAN, load_n * a * (SPAN - x) / SPAN)
    np.testing.assert_allclose(beam.strain_rows(x, None, 0.5) @ u, moment * 0.5 / EI, rtol=1e-9)


def test_rows_are_zero_off_the_span(beam):
    rows = beam.displacement_rows(np.array([-1.0, 0.0, SPAN, SPAN + 0.5]))
    assert rows.nnz == 0 or np.allclose(rows.toarray(), 0.0)


def test_rayleigh_coefficients_give_the_target_ratio():
    alpha, beta = rayleigh_coefficients(0.03, 4.24, 13.70)
    for f in (4.24, 13.70):
        w = 2 * np.pi * f
        assert alpha / (2 * w) + beta * w / 2 == pytest.approx(0.03, rel=1e-12)
    # The paper's plate constants come from the same formula.
    assert alpha == pytest.approx(1.2226, rel=2e-3) and beta == pytest.approx(0.000532, rel=2e-3)
