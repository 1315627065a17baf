"""Vehicle class: axle groups split where a spacing exceeds 2.0 m."""

import pytest

from app.analysis.vehicle_class import vehicle_class


@pytest.mark.parametrize(
    ("spacings_m", "expected"),
    [
        ([3.6, 6.1, 1.3, 1.3], "1+1+3"),  # the paper's tractor-semitrailer
        ([], "1"),
        ([4.0], "1+1"),  # two-axle rigid
        ([1.3], "2"),
        ([2.0], "2"),  # exactly 2.0 m does not exceed the gap
        ([2.0001], "1+1"),
        ([3.0, 1.3, 5.0, 1.3, 1.3], "1+2+3"),
        ([1.2, 1.2, 1.2], "4"),
    ],
)
def test_vehicle_class(spacings_m, expected):
    assert vehicle_class(spacings_m) == expected


def test_custom_gap():
    assert vehicle_class([3.6, 6.1, 1.3, 1.3], group_gap_m=4.0) == "2+3"


@pytest.mark.parametrize("spacings_m", [[0.0], [-1.3], [float("nan")]])
def test_rejects_bad_spacings(spacings_m):
    with pytest.raises(ValueError):
        vehicle_class(spacings_m)
