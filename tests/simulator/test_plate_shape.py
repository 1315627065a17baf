"""BFS shape functions: partition of unity, exact bicubic interpolation, the paper's eqs 5-6."""

from __future__ import annotations

import numpy as np
import pytest

from simulator.bridge.plate import bfs_shape_functions, hermite_1d

A_M, B_M = 0.5, 0.4  # unequal sides catch a swapped x/y scaling


@pytest.fixture
def points() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    return rng.uniform(0.0, 1.0, 200), rng.uniform(0.0, 1.0, 200)


def test_value_functions_sum_to_one(points) -> None:
    s, t = points
    n = bfs_shape_functions(s, t, A_M, B_M)
    np.testing.assert_allclose(n[:, 0::4].sum(axis=1), 1.0, rtol=0, atol=1e-14)


def test_hermite_functions_have_unit_nodal_values_and_slopes() -> None:
    ends = np.array([0.0, 1.0])
    value = hermite_1d(ends, 0.7)
    slope = hermite_1d(ends, 0.7, derivative=1)
    np.testing.assert_allclose(value, [[1, 0, 0, 0], [0, 0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(slope, [[0, 1, 0, 0], [0, 0, 0, 1]], atol=1e-15)


@pytest.mark.parametrize("i", range(4))
@pytest.mark.parametrize("j", range(4))
def test_every_bicubic_monomial_is_interpolated_exactly(points, i: int, j: int) -> None:
    s, t = points
    nodes = np.array([(0.0, 0.0), (A_M, 0.0), (A_M, B_M), (0.0, B_M)])

    def d(p: np.ndarray, k: int) -> np.ndarray:
        return p**k if k >= 0 else np.zeros_like(p)

    nodal = np.column_stack(
        [
            d(nodes[:, 0], i) * d(nodes[:, 1], j),
            i * d(nodes[:, 0], i - 1) * d(nodes[:, 1], j),
            j * d(nodes[:, 0], i) * d(nodes[:, 1], j - 1),
            i * j * d(nodes[:, 0], i - 1) * d(nodes[:, 1], j - 1),
        ]
    ).ravel()
    x, y = s * A_M, t * B_M
    np.testing.assert_allclose(bfs_shape_functions(s, t, A_M, B_M) @ nodal, x**i * y**j, atol=1e-13)
    # Second derivatives too (they give the strain).
    wxx = i * (i - 1) * d(x, i - 2) * y**j
    np.testing.assert_allclose(bfs_shape_functions(s, t, A_M, B_M, 2, 0) @ nodal, wxx, atol=1e-11)


def test_node_one_functions_match_papers_equations_5_and_6(points) -> None:
    s, t = points
    a, b = A_M, B_M
    x, y = s * a, t * b
    n = bfs_shape_functions(s, t, a, b)
    # Eq 5 with the square on (a - x) that the print lost (the value function must
    # vanish with zero slope at x = a).
    eq5 = (b + 2 * y) * (b - y) ** 2 * (a + 2 * x) * (a - x) ** 2 / (a**3 * b**3)
    # Eq 6 is the function of the rotation about X, theta_x = -dw/dy.
    eq6 = -y * (b - y) ** 2 * (a + 2 * x) * (a - x) ** 2 / (a**3 * b**2)
    np.testing.assert_allclose(n[:, 0], eq5, atol=1e-14)
    np.testing.assert_allclose(n[:, 2], -eq6, atol=1e-14)
