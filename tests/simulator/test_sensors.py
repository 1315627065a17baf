"""The paper's gauge layout (section 2.2, Figure 3)."""

import pytest

from simulator.sensors import paper_sensors, sensors_from_dicts


def test_paper_layout_positions_and_groups():
    sensors = paper_sensors()
    assert [s.code for s in sensors] == [f"{g}{i}" for g in "ABC" for i in range(1, 6)]
    by_code = {s.code: s for s in sensors}
    for group, x in (("A", 5.0), ("B", 10.0), ("C", 15.0)):
        for i, y in enumerate((1.5, 3.0, 4.5, 6.0, 7.5), start=1):
            s = by_code[f"{group}{i}"]
            assert (s.x_m, s.y_m, s.group) == (x, y, group)
            assert s.depth_below_neutral_axis_m == 0.5


def test_sensor_list_rejects_duplicates_and_empty():
    with pytest.raises(ValueError, match="unique"):
        sensors_from_dicts([{"code": "S", "x_m": 1.0}, {"code": "S", "x_m": 2.0}])
    with pytest.raises(ValueError):
        sensors_from_dicts([])


def test_registration_shape():
    assert paper_sensors()[0].as_registration() == {"code": "A1", "x_m": 5.0, "y_m": 1.5, "group": "A"}
