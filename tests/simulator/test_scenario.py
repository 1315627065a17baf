"""Scenario files: validation with clear errors, and runs reproducible from file and seed."""

import json

import numpy as np
import pytest

from simulator import scenario as scen


def test_every_bundled_example_is_valid():
    names = {p.stem for p in scen.example_scenarios()}
    assert {"paper_healthy_20ms", "paper_full_through_30", "beam_moving_force"} <= names
    for path in scen.example_scenarios():
        s = scen.load_scenario(path)
        assert s.description


def test_bundled_paper_scenarios_build_the_paper_objects():
    healthy = scen.build(scen.load_scenario("paper_healthy_20ms"))
    assert healthy.bridge.n_dof == 3078
    assert [s.code for s in healthy.sensors][:3] == ["A1", "A2", "A3"]
    assert healthy.vehicle.n_axles == 5 and healthy.road is not None
    assert healthy.f1_hz() == pytest.approx(4.24, abs=0.01)
    damaged = scen.build(scen.load_scenario("paper_full_through_30"))
    # DESIGN.md: 30 % full-through at 8.0 m lowers f1 by about 5.2 %.
    assert damaged.f1_hz() / healthy.f1_hz() - 1 == pytest.approx(-0.0524, abs=0.003)


def test_misspelt_key_is_named(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"speed_ms": 20.0}))
    with pytest.raises(scen.ScenarioError, match="speed_ms"):
        scen.load_scenario(path)


def test_nested_errors_name_the_field():
    with pytest.raises(scen.ScenarioError) as info:
        scen.parse_scenario(
            {
                "bridge": {"type": "plate", "span_m": -1},
                "road": {"road_class": "Z"},
                "damage": {"extent": "half", "loss_fraction": 0.3},
            }
        )
    text = str(info.value)
    for field in ("bridge.plate.span_m", "road.road_class", "damage.extent"):
        assert field in text


def test_unknown_bridge_type_and_vehicle():
    with pytest.raises(scen.ScenarioError, match="bridge"):
        scen.parse_scenario({"bridge": {"type": "arch"}})
    with pytest.raises(scen.ScenarioError, match=r"vehicle\.name"):
        scen.build(scen.parse_scenario({"bridge": {"type": "beam"}, "vehicle": {"name": "bicycle"}}))


def test_damage_on_a_beam_is_refused():
    s = scen.parse_scenario(
        {"bridge": {"type": "beam"}, "damage": {"extent": "full_through", "loss_fraction": 0.1}}
    )
    with pytest.raises(scen.ScenarioError, match="plate"):
        scen.build(s)


def test_not_json_and_missing_file(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(scen.ScenarioError, match="not valid JSON"):
        scen.load_scenario(path)
    with pytest.raises(scen.ScenarioError, match="not found"):
        scen.load_scenario(tmp_path / "missing.json")


BEAM_ROAD = {
    "bridge": {"type": "beam", "span_m": 20.0, "damping_ratio": 0.02, "n_elements": 20},
    "vehicle": {"name": "quarter_car", "lane_centre_y_m": 0.0},
    "road": {"road_class": "B", "seed": 5, "approach_m": 50.0},
    "sensors": [{"code": "M", "x_m": 10.0}],
    "speed_m_s": 15.0,
}


def test_runs_are_reproducible_from_file_and_seed(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(BEAM_ROAD))
    a = scen.build(scen.load_scenario(path)).run()
    b = scen.build(scen.load_scenario(path)).run()
    np.testing.assert_array_equal(a.strain_microstrain, b.strain_microstrain)
    other = dict(BEAM_ROAD, road={**BEAM_ROAD["road"], "seed": 6})
    c = scen.build(scen.parse_scenario(other)).run()
    assert not np.allclose(a.strain_microstrain, c.strain_microstrain)


def test_saved_road_file_gives_the_same_crossing(tmp_path):
    generated = scen.build(scen.parse_scenario(BEAM_ROAD))
    generated.road.save(tmp_path / "road.npz")
    path = tmp_path / "s.json"
    path.write_text(json.dumps(dict(BEAM_ROAD, road={"file": "road.npz", "approach_m": 50.0})))
    from_file = scen.build(scen.load_scenario(path))  # relative to the scenario file
    np.testing.assert_array_equal(from_file.run().strain_microstrain, generated.run().strain_microstrain)
    path.write_text(json.dumps(dict(BEAM_ROAD, road={"file": "nope.npz"})))
    with pytest.raises(scen.ScenarioError, match=r"road\.file"):
        scen.build(scen.load_scenario(path))


def test_with_sensors_keeps_those_gauges_and_their_traces():
    """A gauge's strain does not depend on which others are recorded: the 3-gauge crossing's
    traces are the 15-gauge crossing's rows for A3, B3, C3 (modal superposition per gauge)."""
    full = scen.build(scen.Scenario(speed_m_s=20.0)).run()
    chosen = scen.Scenario(speed_m_s=20.0).with_sensors(["A3", "B3", "C3"])
    built = scen.build(chosen)
    assert [s.as_registration() for s in built.sensors] == [
        {"code": "A3", "x_m": 5.0, "y_m": 4.5, "group": "A"},
        {"code": "B3", "x_m": 10.0, "y_m": 4.5, "group": "B"},
        {"code": "C3", "x_m": 15.0, "y_m": 4.5, "group": "C"},
    ]
    part = built.run()
    rows = [full.sensor_codes.index(code) for code in ("A3", "B3", "C3")]
    np.testing.assert_allclose(
        part.strain_microstrain,
        full.strain_microstrain[rows],
        rtol=1e-9,
        atol=1e-9 * np.abs(full.strain_microstrain).max(),
    )


@pytest.mark.parametrize("codes", [["A3", "X9"], [], ["A3", "A3"]])
def test_with_sensors_names_what_is_wrong(codes):
    with pytest.raises(scen.ScenarioError, match="A1, A2, A3"):
        scen.Scenario().with_sensors(codes)
