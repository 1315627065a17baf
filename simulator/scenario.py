"""Scenario files: one JSON document describes a reproducible simulation.

Every run is a function of its scenario file (and the seeds inside it). Example
(``simulator/scenarios/paper_healthy_20ms.json``)::

    {
      "description": "Paper plate, healthy, paper truck at 20 m/s on a class A road",
      "bridge": {"type": "plate"},                    # every plate parameter has the paper default
      "damage": null,                                  # or {"extent": "full_through", "loss_fraction": 0.3, ...}
      "vehicle": {"name": "paper_5axle", "lane_centre_y_m": 2.25},
      "road": {"road_class": "A", "seed": 1, "file": null, "approach_m": 100.0},
      "sensors": "paper",                              # or [{"code": "S1", "x_m": 10, "y_m": 4.5, "group": "B"}]
      "speed_m_s": 20.0,
      "dt_s": 0.001,
      "n_modes": 10,
      "noise": {"std_microstrain": 0.0, "relative_to_peak": 0.0, "seed": 0},
      "downsample": 1
    }

Fields
------
bridge
    ``{"type": "plate", span_m, width_m, thickness_m, element_size_m, youngs_x_pa,
    youngs_y_pa, shear_modulus_pa, poisson, density_kg_m3, rayleigh_alpha,
    rayleigh_beta}`` (defaults: DESIGN.md) or ``{"type": "beam", span_m,
    flexural_rigidity_n_m2, mass_per_length_kg_m, n_elements, damping_ratio}``.
damage
    ``null`` or ``{extent: full_through | part_through_1 | part_through_2,
    loss_fraction: 0..1, centre_x_m (8.0), length_m (3.0), shape: uniform | triangular}``
    (plate only).
vehicle
    ``name`` from the vehicle registry (moving_force, sprung_mass, quarter_car,
    paper_5axle, rigid_2axle, rigid_3axle, artic_6axle) and the transverse position
    of its centre line ``lane_centre_y_m`` (2.25 m: centred in the loaded half).
road
    ``road_class``: smooth or ISO 8608 A-E; ``seed`` of the random phases; ``file``
    a saved profile to use instead (relative paths are relative to the scenario
    file); ``approach_m`` road before the bridge.
sensors
    ``"paper"`` (A1-C5) or a list of gauges.
speed_m_s, dt_s, n_modes, solver, static_correction, tolerance, max_iterations
    Crossing and solver settings (defaults: :mod:`simulator.vbi`).
lead_s, tail_s
    Record kept before the first axle enters (bridge at rest) and after the last
    axle leaves (the bridge's free vibration, integrated), s; default 0 (the paper's
    window). A B-WIM-like record: :data:`simulator.vbi.REALISTIC_LEAD_S`,
    :data:`simulator.vbi.REALISTIC_TAIL_S`.
noise, downsample
    Output settings (:mod:`simulator.output`).

Validation uses pydantic with ``extra="forbid"``: a misspelt key is an error that
names it, never silently ignored.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from simulator import vbi
from simulator.sensors import Sensor, paper_sensors, sensors_from_dicts

SCENARIO_DIR = Path(__file__).parent / "scenarios"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PlateSpec(_Strict):
    """The orthotropic plate deck; defaults are the paper's bridge (DESIGN.md)."""

    type: Literal["plate"] = "plate"
    span_m: float = Field(20.0, gt=0)
    width_m: float = Field(9.0, gt=0)
    thickness_m: float = Field(1.0, gt=0)
    element_size_m: float = Field(0.5, gt=0)
    youngs_x_pa: float = Field(35.0e9, gt=0)
    youngs_y_pa: float = Field(32.2e9, gt=0)
    shear_modulus_pa: float = Field(14.0e9, gt=0)
    poisson: float = Field(0.2, ge=0, lt=0.5)
    density_kg_m3: float = Field(2530.0, gt=0)
    rayleigh_alpha: float = Field(1.222554, ge=0)
    rayleigh_beta: float = Field(0.000532, ge=0)


class BeamSpec(_Strict):
    """Simply supported Euler-Bernoulli beam; defaults: the classic 25 m beam of Yang & Yau."""

    type: Literal["beam"]
    span_m: float = Field(25.0, gt=0)
    flexural_rigidity_n_m2: float = Field(3.5e10 * 1.3901, gt=0)
    mass_per_length_kg_m: float = Field(18358.0, gt=0)
    n_elements: int = Field(40, ge=2, le=2000)
    damping_ratio: float = Field(0.0, ge=0, lt=1)


class DamageSpec(_Strict):
    extent: Literal["full_through", "part_through_1", "part_through_2"]
    loss_fraction: float = Field(ge=0, lt=1)
    centre_x_m: float = 8.0
    length_m: float = Field(3.0, gt=0)
    shape: Literal["uniform", "triangular"] = "uniform"


class VehicleSpec(_Strict):
    name: str
    lane_centre_y_m: float = vbi.DEFAULT_LANE_CENTRE_Y_M


class RoadSpec(_Strict):
    road_class: Literal["smooth", "A", "B", "C", "D", "E"] = "smooth"
    seed: int = Field(0, ge=0)
    file: str | None = None
    approach_m: float = Field(vbi.DEFAULT_APPROACH_M, ge=0)


class SensorSpec(_Strict):
    code: str = Field(min_length=1, max_length=32)
    x_m: float
    y_m: float = 0.0
    group: str = ""
    depth_below_neutral_axis_m: float = Field(0.5, gt=0)


class NoiseSpec(_Strict):
    std_microstrain: float = Field(0.0, ge=0)
    relative_to_peak: float = Field(0.0, ge=0)
    seed: int | None = Field(0, ge=0)


class Scenario(_Strict):
    """A complete, validated scenario (see the module docstring)."""

    description: str = ""
    bridge: Annotated[PlateSpec | BeamSpec, Field(discriminator="type")] = PlateSpec()
    damage: DamageSpec | None = None
    vehicle: VehicleSpec = VehicleSpec(name="paper_5axle")
    road: RoadSpec = RoadSpec()
    sensors: Literal["paper"] | list[SensorSpec] = "paper"
    speed_m_s: float = Field(20.0, gt=0, le=250)
    dt_s: float = Field(vbi.DEFAULT_DT_S, gt=0, le=0.01)
    n_modes: int = Field(vbi.DEFAULT_N_MODES, ge=1, le=500)
    solver: Literal["modal", "direct"] = "modal"
    static_correction: bool = True
    tolerance: float = Field(vbi.CONVERGENCE_TOLERANCE, gt=0, lt=1)
    max_iterations: int = Field(vbi.MAX_ITERATIONS, ge=1, le=200)
    lead_s: float = Field(0.0, ge=0, le=60)
    tail_s: float = Field(0.0, ge=0, le=60)
    noise: NoiseSpec = NoiseSpec()
    downsample: int = Field(1, ge=1, le=1000)
    base_dir: str | None = Field(None, exclude=True, description="Set by load_scenario; resolves road.file.")

    def with_overrides(self, **changes: Any) -> Scenario:
        """A copy with top-level fields replaced, validated again."""
        data = self.model_dump()
        data.update({k: v for k, v in changes.items() if v is not None})
        data["base_dir"] = self.base_dir
        return Scenario.model_validate(data)

    def with_sensors(self, codes: Sequence[str]) -> Scenario:
        """A copy keeping only the gauges named in ``codes``, in that order.

        For a passage that fits a bridge registered with fewer gauges (the README's example
        has A3, B3, C3 of the paper's 15): the service refuses a trace of an unregistered
        sensor. Raises :class:`ScenarioError` naming unknown codes and the ones there are.
        """
        if self.sensors == "paper":
            available = paper_sensors(self.bridge.span_m, getattr(self.bridge, "width_m", 0.0))
        else:
            available = sensors_from_dicts(item.model_dump() for item in self.sensors)
        by_code = {s.code: s for s in available}
        unknown = [code for code in codes if code not in by_code]
        if unknown or not codes or len(set(codes)) != len(codes):
            raise ScenarioError(
                f"--sensors: need distinct codes of this scenario's gauges ({', '.join(by_code)}); "
                f"got {', '.join(codes) or 'none'}" + (f" (unknown: {', '.join(unknown)})" if unknown else "")
            )
        chosen = [by_code[code] for code in codes]
        return self.with_overrides(
            sensors=[
                {
                    "code": s.code,
                    "x_m": s.x_m,
                    "y_m": s.y_m,
                    "group": s.group,
                    "depth_below_neutral_axis_m": s.depth_below_neutral_axis_m,
                }
                for s in chosen
            ]
        )


class ScenarioError(ValueError):
    """A scenario file that cannot be read or is invalid; the message names the fields."""


def _format_errors(error: ValidationError) -> str:
    lines = []
    for item in error.errors():
        where = ".".join(str(p) for p in item["loc"]) or "(root)"
        lines.append(f"  {where}: {item['msg']}")
    return "\n".join(lines)


def parse_scenario(data: Any, base_dir: str | Path | None = None, source: str = "scenario") -> Scenario:
    """Validate a scenario mapping; raise :class:`ScenarioError` naming every bad field."""
    if isinstance(data, dict):
        data = {**data, "base_dir": str(base_dir) if base_dir is not None else None}
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(f"invalid {source}:\n{_format_errors(error)}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; a bare name is looked up in ``simulator/scenarios``."""
    candidate = Path(path)
    if not candidate.exists() and not candidate.suffix:
        candidate = SCENARIO_DIR / f"{candidate.name}.json"
    elif not candidate.exists() and (SCENARIO_DIR / candidate.name).exists():
        candidate = SCENARIO_DIR / candidate.name
    try:
        data = json.loads(candidate.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"scenario file not found: {path}") from None
    except json.JSONDecodeError as error:
        raise ScenarioError(f"{candidate}: not valid JSON ({error})") from None
    return parse_scenario(data, candidate.resolve().parent, str(candidate))


def example_scenarios() -> list[Path]:
    """The example scenario files shipped in ``simulator/scenarios``."""
    return sorted(SCENARIO_DIR.glob("*.json"))


# --------------------------------------------------------------------------- building
@dataclass(frozen=True)
class BuiltScenario:
    """The objects a scenario describes, ready to run.

    Attributes
    ----------
    scenario : Scenario
    bridge : BridgeModel
    sensors : tuple of Sensor
    vehicle : Vehicle
    road : RoadProfile or None (smooth)
    solver : ModalSolver or DirectSolver
    """

    scenario: Scenario
    bridge: Any
    sensors: tuple[Sensor, ...]
    vehicle: Any
    road: Any
    solver: Any

    def run(self, speed_m_s: float | None = None) -> vbi.CrossingResult:
        """One crossing at the scenario's speed (or ``speed_m_s``)."""
        s = self.scenario
        return vbi.simulate_crossing(
            self.solver,
            self.vehicle,
            speed_m_s if speed_m_s is not None else s.speed_m_s,
            self.road,
            lane_centre_y_m=s.vehicle.lane_centre_y_m,
            dt_s=s.dt_s,
            approach_m=s.road.approach_m,
            tolerance=s.tolerance,
            max_iterations=s.max_iterations,
            lead_s=s.lead_s,
            tail_s=s.tail_s,
        )

    def f1_hz(self) -> float:
        """First natural frequency of the bridge as modelled, Hz."""
        basis = getattr(self.solver, "basis", None)
        return float((basis if basis is not None else self.bridge.modes(1)).frequencies_hz[0])


def build_bridge(bridge: PlateSpec | BeamSpec, damage: DamageSpec | None = None) -> Any:
    """Bridge model of a spec (cached: equal specs share one model and its factorisations)."""
    return _build_bridge_cached(bridge, damage)


@lru_cache(maxsize=16)
def _build_bridge_cached(bridge: PlateSpec | BeamSpec, damage: DamageSpec | None) -> Any:
    if isinstance(bridge, BeamSpec):
        if damage is not None:
            raise ScenarioError("damage is modelled on the plate only; use bridge.type = plate")
        from simulator.bridge.beam import SimplySupportedBeam

        return SimplySupportedBeam.with_damping_ratio(
            bridge.span_m,
            bridge.flexural_rigidity_n_m2,
            bridge.mass_per_length_kg_m,
            bridge.damping_ratio,
            bridge.n_elements,
        )
    from simulator.bridge.damage import Damage
    from simulator.bridge.plate import PlateConfig, PlateModel

    config = PlateConfig(**bridge.model_dump(exclude={"type"}))
    return PlateModel(config, Damage(**damage.model_dump()) if damage is not None else None)


def build_sensors(scenario: Scenario, bridge: Any) -> tuple[Sensor, ...]:
    if scenario.sensors == "paper":
        return paper_sensors(bridge.span_m, bridge.width_m)
    return sensors_from_dicts(item.model_dump() for item in scenario.sensors)


def build_vehicle(spec: VehicleSpec) -> Any:
    from simulator import vehicles

    try:
        return vehicles.vehicle_by_name(spec.name)
    except KeyError as error:
        raise ScenarioError(f"vehicle.name: {error}") from None


def build_road(spec: RoadSpec, span_m: float, base_dir: str | None) -> Any:
    """Road profile in bridge coordinates, or None for a smooth road."""
    if spec.file is not None:
        from simulator.road import RoadProfile

        path = Path(spec.file)
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        if not path.exists():
            raise ScenarioError(f"road.file: {path} does not exist")
        return RoadProfile.load(path)
    if spec.road_class == "smooth":
        return None
    from simulator.road import generate_road_profile

    return _generated_road(spec.road_class, spec.seed, span_m, spec.approach_m, generate_road_profile)


@lru_cache(maxsize=32)
def _generated_road(road_class: str, seed: int, span_m: float, approach_m: float, generate: Any) -> Any:
    # The tail after the bridge must carry the front axle until the last axle leaves.
    return generate(road_class, seed, span_m, approach_m=approach_m, tail_m=40.0)


def build_solver(scenario: Scenario, bridge: Any, sensors: tuple[Sensor, ...]) -> Any:
    if scenario.solver == "direct":
        return vbi.DirectSolver(bridge, sensors)
    return _modal_solver_cached(bridge, sensors, scenario.n_modes, scenario.static_correction)


@lru_cache(maxsize=16)
def _modal_solver_cached(bridge: Any, sensors: tuple[Sensor, ...], n_modes: int, static_correction: bool):
    return vbi.ModalSolver(bridge, sensors, n_modes=n_modes, static_correction=static_correction)


def build(scenario: Scenario) -> BuiltScenario:
    """Every object of a scenario. Bridges and modal solvers are cached between calls."""
    bridge = build_bridge(scenario.bridge, scenario.damage)
    sensors = build_sensors(scenario, bridge)
    return BuiltScenario(
        scenario=scenario,
        bridge=bridge,
        sensors=sensors,
        vehicle=build_vehicle(scenario.vehicle),
        road=build_road(scenario.road, bridge.span_m, scenario.base_dir),
        solver=build_solver(scenario, bridge, sensors),
    )
