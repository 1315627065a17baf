"""Velocity bins: floor(speed / width) with float-edge snapping."""

import math

import numpy as np
import pytest

from app.analysis.binning import bin_bounds_m_s, velocity_bin, velocity_bins


@pytest.mark.parametrize(
    ("speed_m_s", "width_m_s", "expected"),
    [
        (0.9, 0.3, 3),
        (31 * 0.3, 0.3, 31),  # 9.299999999999999 / 0.3 = 30.999999999999996
        (7.56 / 3.6, 0.3, 7),  # 7.56 km/h = 2.0999999999999996 m/s
        (0.3, 0.1, 3),  # 2.9999999999999996
        (0.0, 0.3, 0),
        (0.2999, 0.3, 0),
        (0.8999, 0.3, 2),  # a real 0.1 mm/s below the edge stays in the lower bin
        (22.4, 0.3, 74),  # 74.67
        (30.0, 0.3, 100),
    ],
)
def test_velocity_bin(speed_m_s, width_m_s, expected):
    assert velocity_bin(speed_m_s, width_m_s) == expected
    assert isinstance(velocity_bin(speed_m_s, width_m_s), int)


def test_every_edge_and_every_centre_of_a_sweep():
    # A simulator sweeps k * 0.3 m/s; each edge belongs to its own bin, each centre too.
    for k in range(400):
        assert velocity_bin(k * 0.3, 0.3) == k
        assert velocity_bin(k * 0.3 + 0.15, 0.3) == k


def test_plain_floor_would_fail_on_these_edges():
    # Guard that the cases above really exercise the snapping.
    assert math.floor(31 * 0.3 / 0.3) == 30
    assert math.floor(7.56 / 3.6 / 0.3) == 6


def test_vectorised_matches_scalar():
    speeds = np.array([0.0, 0.9, 31 * 0.3, 7.56 / 3.6, 22.4, 0.8999])
    assert velocity_bins(speeds, 0.3).tolist() == [velocity_bin(s, 0.3) for s in speeds]


@pytest.mark.parametrize(
    ("speed_m_s", "width_m_s"),
    [(-0.1, 0.3), (float("nan"), 0.3), (float("inf"), 0.3), (1.0, 0.0), (1.0, -0.3)],
)
def test_rejects_bad_inputs(speed_m_s, width_m_s):
    with pytest.raises(ValueError):
        velocity_bin(speed_m_s, width_m_s)


def test_bin_bounds_contain_their_speeds():
    lo, hi = bin_bounds_m_s(74, 0.3)
    assert lo == pytest.approx(22.2) and hi == pytest.approx(22.5)
    assert lo <= 22.4 < hi
    assert bin_bounds_m_s(0, 0.3) == (0.0, 0.3)
    with pytest.raises(ValueError):
        bin_bounds_m_s(-1, 0.3)
