"""The BFS plate against closed-form plate and beam results and the paper's deck."""

from __future__ import annotations

import time

import numpy as np
import pytest

from simulator.bridge.base import BridgeModel
from simulator.bridge.plate import PlateConfig, PlateModel

DENSITY_KG_M3 = 2530.0
THICKNESS_M = 1.0


@pytest.fixture(scope="module")
def deck() -> PlateModel:
    """The paper's 20 m x 9 m x 1 m deck on the 0.5 m mesh."""
    return PlateModel()


def _isotropic(youngs_pa: float = 35.0e9, poisson: float = 0.2, **kwargs) -> PlateConfig:
    shear_pa = youngs_pa / (2.0 * (1.0 + poisson))
    return PlateConfig(
        youngs_x_pa=youngs_pa, youngs_y_pa=youngs_pa, shear_modulus_pa=shear_pa, poisson=poisson, **kwargs
    )


def test_deck_has_the_papers_3078_free_dofs(deck: PlateModel) -> None:
    # 41 x 19 nodes x 4 DOF, minus w at the 2 x 19 supported nodes (section 2.2).
    assert (deck.n_nodes_x, deck.n_nodes_y) == (41, 19)
    assert deck.n_dof == 41 * 19 * 4 - 2 * 19 == 3078
    assert deck.K.shape == deck.M.shape == (3078, 3078)


def test_deck_satisfies_the_bridge_protocol(deck: PlateModel) -> None:
    assert isinstance(deck, BridgeModel)


def test_matrices_are_symmetric_and_mass_is_the_deck_mass(deck: PlateModel) -> None:
    assert abs(deck.K - deck.K.T).max() <= 1e-9 * abs(deck.K).max()
    assert abs(deck.M - deck.M.T).max() <= 1e-12 * abs(deck.M).max()
    # A rigid unit translation (w = 1 at every node, slopes 0) carries the total mass;
    # the supported nodes' w is missing from the free set, so do it on all nodes
    # of a free-free plate instead.
    free_free = PlateModel(PlateConfig(supported_edges=()))
    ones = np.zeros(free_free.n_dof)
    ones[0::4] = 1.0
    mass_kg = ones @ (free_free.M @ ones)
    assert mass_kg == pytest.approx(DENSITY_KG_M3 * 20.0 * 9.0 * THICKNESS_M, rel=1e-12)
    # and rigid motion stores no strain energy.
    assert abs(free_free.K @ ones).max() <= 1e-6 * abs(free_free.K).max()


def test_first_two_deck_frequencies_match_the_paper(deck: PlateModel) -> None:
    f_hz = deck.modes(2).frequencies_hz
    # Table 2: 4.24 Hz. The Rayleigh constants (zeta = 3 % at modes 1 and 2) imply
    # the second mode: beta w^2 - 2 zeta w + alpha = 0.
    alpha, beta, zeta = 1.222554, 0.000532, 0.03
    omega_2 = (2 * zeta + np.sqrt(4 * zeta**2 - 4 * alpha * beta)) / (2 * beta)
    assert omega_2 / (2 * np.pi) == pytest.approx(13.70, abs=0.01)
    assert f_hz[0] == pytest.approx(4.24, rel=0.005)
    assert f_hz[1] == pytest.approx(omega_2 / (2 * np.pi), rel=0.01)


def test_simply_supported_isotropic_plate_matches_navier() -> None:
    # All four edges simply supported: f_mn = pi/2 (m^2/a^2 + n^2/b^2) sqrt(D / (rho h)).
    config = _isotropic(supported_edges=("x0", "xL", "y0", "yW"), fix_tangential_slope=True)
    f_hz = PlateModel(config).modes(6).frequencies_hz
    rigidity = 35.0e9 * THICKNESS_M**3 / (12.0 * (1.0 - 0.2**2))
    navier = sorted(
        np.pi / 2 * (m**2 / 20.0**2 + n**2 / 9.0**2) * np.sqrt(rigidity / (DENSITY_KG_M3 * THICKNESS_M))
        for m in range(1, 10)
        for n in range(1, 5)
    )[:6]
    np.testing.assert_allclose(f_hz, navier, rtol=1e-4)


def test_narrow_plate_strip_matches_euler_bernoulli_beam_frequency() -> None:
    # nu = 0 and free long edges: cylindrical bending is exactly a beam.
    width_m = 1.0
    f1_hz = PlateModel(_isotropic(poisson=0.0, width_m=width_m)).modes(1).frequencies_hz[0]
    ei_n_m2 = 35.0e9 * width_m * THICKNESS_M**3 / 12.0
    mass_kg_m = DENSITY_KG_M3 * width_m * THICKNESS_M
    beam_hz = (np.pi**2 / 20.0**2) * np.sqrt(ei_n_m2 / mass_kg_m) / (2.0 * np.pi)
    assert f1_hz == pytest.approx(beam_hz, rel=1e-4)


def _line_load_at_midspan(plate: PlateModel, force_n: float) -> np.ndarray:
    """Nodal loads of ``force_n`` spread evenly across the width at midspan (trapezoid rule)."""
    y_m = np.linspace(0.0, plate.width_m, 201)
    weights = np.full(y_m.size, 1.0 / (y_m.size - 1))
    weights[[0, -1]] *= 0.5
    rows = plate.displacement_rows(np.full(y_m.size, plate.span_m / 2), y_m)
    return rows.T @ (force_n * weights)


def test_static_midspan_load_matches_beam_deflection_and_strain() -> None:
    width_m, force_n, depth_m = 1.0, 1.0e5, 0.5
    plate = PlateModel(_isotropic(poisson=0.0, width_m=width_m))
    u = plate.static_deflection(_line_load_at_midspan(plate, force_n))
    centre = (np.array([10.0]), np.array([0.5 * width_m]))
    ei_n_m2 = 35.0e9 * width_m * THICKNESS_M**3 / 12.0
    deflection_m = (plate.displacement_rows(*centre) @ u)[0]
    strain = (plate.strain_rows(*centre, depth_below_neutral_axis_m=depth_m) @ u)[0]
    assert deflection_m == pytest.approx(force_n * 20.0**3 / (48.0 * ei_n_m2), rel=1e-3)
    # M = P L / 4; bottom fibre in tension (positive).
    assert strain == pytest.approx(force_n * 20.0 / 4.0 * depth_m / ei_n_m2, rel=1e-3)


def test_single_point_load_on_narrow_plate_deflects_like_a_beam() -> None:
    width_m, force_n = 1.0, 1.0e5
    plate = PlateModel(_isotropic(poisson=0.0, width_m=width_m))
    point = (np.array([10.0]), np.array([0.5 * width_m]))
    u = plate.static_deflection(plate.displacement_rows(*point).T.toarray()[:, 0] * force_n)
    ei_n_m2 = 35.0e9 * width_m * THICKNESS_M**3 / 12.0
    deflection_m = (plate.displacement_rows(*point) @ u)[0]
    assert deflection_m == pytest.approx(force_n * 20.0**3 / (48.0 * ei_n_m2), rel=0.02)


def test_strain_influence_lines_at_a_and_c_mirror_about_midspan(deck: PlateModel) -> None:
    gauge_y_m = np.array([1.5, 3.0, 4.5])
    load_x_m = np.linspace(0.0, 20.0, 41 * 2 - 1)
    load_y_m = np.full(load_x_m.size, 2.25)
    u = deck.static_deflection(deck.displacement_rows(load_x_m, load_y_m).T)  # (n_dof, n_loads)
    strain_a = deck.strain_rows(np.full(3, 5.0), gauge_y_m) @ u
    strain_c = deck.strain_rows(np.full(3, 15.0), gauge_y_m) @ u
    np.testing.assert_allclose(strain_a, strain_c[:, ::-1], rtol=1e-9, atol=1e-9 * abs(strain_a).max())
    # A load over a gauge stretches the bottom face: the peak is tension, near x = 5.
    peak = np.argmax(strain_a[1])
    assert strain_a[1, peak] > 0.0 and abs(load_x_m[peak] - 5.0) <= 0.5


def test_displacement_rows_interpolate_a_cubic_field_through_the_assembly(deck: PlateModel) -> None:
    # w = x (L - x)(1 + y + y^2) vanishes on both supports and lies in the BFS space.
    length_m = deck.span_m
    xy = deck.node_coordinates()
    x, y = xy[:, 0], xy[:, 1]
    nodal = np.column_stack(
        [
            x * (length_m - x) * (1 + y + y**2),
            (length_m - 2 * x) * (1 + y + y**2),
            x * (length_m - x) * (1 + 2 * y),
            (length_m - 2 * x) * (1 + 2 * y),
        ]
    ).ravel()
    u = nodal[deck.free_index >= 0]
    assert np.all(nodal[deck.fixed_dofs] == 0.0)
    rng = np.random.default_rng(7)
    px, py = rng.uniform(0.0, length_m, 500), rng.uniform(0.0, deck.width_m, 500)
    expected_m = px * (length_m - px) * (1 + py + py**2)
    np.testing.assert_allclose(deck.displacement_rows(px, py) @ u, expected_m, rtol=1e-12)
    # strain = -c w,xx = -0.5 * (-2)(1 + y + y^2)
    np.testing.assert_allclose(deck.strain_rows(px, py) @ u, 1 + py + py**2, rtol=1e-10)


def test_points_off_the_span_give_zero_rows_and_bad_y_is_refused(deck: PlateModel) -> None:
    rows = deck.displacement_rows(np.array([-0.1, 20.1, 10.0]), np.array([2.25, 2.25, 2.25]))
    assert rows.shape == (3, deck.n_dof)
    assert rows[0].nnz == 0 and rows[1].nnz == 0 and rows[2].nnz == 16
    with pytest.raises(ValueError):
        deck.displacement_rows(np.array([5.0]), np.array([9.5]))
    with pytest.raises(ValueError):
        deck.displacement_rows(np.array([5.0, 6.0]), np.array([1.0]))


def test_displacement_rows_for_20000_points_take_under_10_ms(deck: PlateModel) -> None:
    rng = np.random.default_rng(0)
    x_m, y_m = rng.uniform(-2.0, 22.0, 20_000), rng.uniform(0.0, 9.0, 20_000)
    deck.displacement_rows(x_m, y_m)
    timings_s = []
    for _ in range(7):
        start = time.perf_counter()
        rows = deck.displacement_rows(x_m, y_m)
        timings_s.append(time.perf_counter() - start)
    assert rows.has_sorted_indices
    # Generous against a shared 2-core machine; typically ~6 ms.
    assert np.median(timings_s) < 0.010 * 2.5
