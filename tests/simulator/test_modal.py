"""Modal analysis: mass normalisation, Rayleigh damping, agreement with a dense solve."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse

from simulator.bridge.modal import modal_basis, rayleigh_damping_ratios
from simulator.bridge.plate import PlateConfig, PlateModel


@pytest.fixture(scope="module")
def coarse_deck() -> PlateModel:
    return PlateModel(PlateConfig(element_size_m=1.0))  # 820 DOF: a dense solve is cheap


def test_shapes_are_mass_normalised_and_stiffness_orthogonal(coarse_deck: PlateModel) -> None:
    basis = coarse_deck.modes(12)
    phi = basis.shapes
    np.testing.assert_allclose(phi.T @ (coarse_deck.M @ phi), np.eye(12), atol=1e-10)
    omega2 = (2 * np.pi * basis.frequencies_hz) ** 2
    np.testing.assert_allclose(phi.T @ (coarse_deck.K @ phi), np.diag(omega2), atol=1e-8 * omega2.max())
    assert np.all(np.diff(basis.frequencies_hz) > 0.0)


def test_frequencies_match_a_dense_generalised_eigensolve(coarse_deck: PlateModel) -> None:
    dense = scipy.linalg.eigh(
        coarse_deck.K.toarray(), coarse_deck.M.toarray(), eigvals_only=True, subset_by_index=[0, 9]
    )
    np.testing.assert_allclose(coarse_deck.modes(10).frequencies_hz, np.sqrt(dense) / (2 * np.pi), rtol=1e-9)


def test_rayleigh_ratios_are_three_percent_at_the_papers_two_anchor_frequencies() -> None:
    # The paper's alpha, beta were chosen for zeta = 0.03 at two frequencies; those
    # are the roots of beta w^2 - 2 zeta w + alpha = 0, where the ratio is exactly 0.03.
    alpha, beta = 1.222554, 0.000532
    roots = np.roots([beta, -0.06, alpha])
    np.testing.assert_allclose(rayleigh_damping_ratios(roots, alpha, beta), 0.03, rtol=1e-12)
    # Between the anchors the ratio is below 3 %, above the upper one it grows with beta.
    assert rayleigh_damping_ratios(np.array([roots.mean()]), alpha, beta)[0] < 0.03
    assert rayleigh_damping_ratios(np.array([3 * roots.max()]), alpha, beta)[0] > 0.03


def test_deck_damping_is_three_percent_on_its_first_two_modes() -> None:
    ratios = PlateModel().modes(3).damping_ratios
    np.testing.assert_allclose(ratios[:2], 0.03, atol=2e-4)


def test_spring_mass_chain_has_its_closed_form_frequencies() -> None:
    # Fixed-fixed chain of n equal masses m and springs k:
    # omega_j = 2 sqrt(k/m) sin(j pi / (2 (n + 1))).
    n, k_n_m, m_kg = 50, 1.0e6, 10.0
    K = scipy.sparse.diags([-k_n_m, 2 * k_n_m, -k_n_m], [-1, 0, 1], shape=(n, n), format="csr")
    M = scipy.sparse.identity(n, format="csr") * m_kg
    basis = modal_basis(K, M, 5)
    j = np.arange(1, 6)
    expected_hz = 2 * np.sqrt(k_n_m / m_kg) * np.sin(j * np.pi / (2 * (n + 1))) / (2 * np.pi)
    np.testing.assert_allclose(basis.frequencies_hz, expected_hz, rtol=1e-10)


def test_bad_mode_counts_and_unsupported_structures_are_refused() -> None:
    K = scipy.sparse.csr_matrix(np.array([[1.0, -1.0], [-1.0, 1.0]]) * 1e3)
    M = scipy.sparse.identity(2, format="csr")
    with pytest.raises(ValueError):
        modal_basis(K + 1e3 * M, M, 2)
    with pytest.raises((ValueError, RuntimeError)):
        singular = scipy.sparse.csr_matrix(np.diag([0.0, 0.0, 1.0]))
        modal_basis(singular, scipy.sparse.identity(3, format="csr"), 1)


def test_modes_are_cached_and_read_only(coarse_deck: PlateModel) -> None:
    basis = coarse_deck.modes(4)
    assert coarse_deck.modes(4) is basis
    with pytest.raises(ValueError):
        basis.shapes[0, 0] = 1.0
