"""Mesh convergence of the deck's first frequency (rate fitted on log errors).

BFS elements are bicubic and the plate operator is of order 2m = 4, so
eigenvalue errors fall as h^(2 (p + 1 - m)) = h^4. The reference is the 0.25 m
mesh, whose own error (about 2e-8 relative, from a 0.125 m run) is far below
the errors fitted here.
"""

from __future__ import annotations

import numpy as np
import pytest

from simulator.bridge.plate import PlateConfig, PlateModel

SIZES_M = np.array([2.0, 1.0, 0.5])


def _f1_hz(element_size_m: float, fix_tangential_slope: bool) -> float:
    config = PlateConfig(element_size_m=element_size_m, fix_tangential_slope=fix_tangential_slope)
    return float(PlateModel(config).modes(1).frequencies_hz[0])


@pytest.mark.parametrize(
    ("fix_tangential_slope", "direction"),
    [
        # Paper's supports (w fixed at nodes only): the edge may bulge between
        # nodes, a relaxation, so f1 rises to the limit.
        (False, +1.0),
        # w = 0 along the whole edge: a conforming space, so f1 falls to the limit.
        (True, -1.0),
    ],
)
def test_first_frequency_converges_monotonically_at_fourth_order(
    fix_tangential_slope: bool, direction: float
) -> None:
    reference_hz = _f1_hz(0.25, fix_tangential_slope)
    f1_hz = np.array([_f1_hz(h, fix_tangential_slope) for h in SIZES_M])
    signed_errors = direction * (reference_hz - f1_hz) / reference_hz
    assert np.all(signed_errors > 0.0)
    assert np.all(np.diff(signed_errors) < 0.0)  # monotone
    rate = np.polyfit(np.log(SIZES_M), np.log(signed_errors), 1)[0]
    assert 3.3 <= rate <= 4.7
    # The paper's 0.5 m mesh is converged far beyond the 3 significant digits of Table 2.
    assert signed_errors[-1] < 1e-6
