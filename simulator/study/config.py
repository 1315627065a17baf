"""What a detection study runs: its sizes, its scenarios and its bridge states."""

from __future__ import annotations

from dataclasses import dataclass, replace

from simulator.study.engine import BridgeState
from simulator.traffic import Climate

__all__ = ["CONFOUNDED_STATES", "DAMAGED", "HEALTHY", "REFERENCE_STATES", "StudyConfig"]

HEALTHY = BridgeState("healthy")
DAMAGED = (
    BridgeState("part_through_1_10", "part_through_1", 10),
    BridgeState("part_through_1_30", "part_through_1", 30),
    BridgeState("full_through_10", "full_through", 10),
    BridgeState("full_through_30", "full_through", 30),
)
REFERENCE_STATES = (HEALTHY, *DAMAGED)
CONFOUNDED_STATES = (HEALTHY, DAMAGED[0])
"""The confounded scenario's states: healthy and the hardest crack (the 30 % full-through one is
seen with P = 1 in every setting, so its pool would only add minutes)."""

STUDY_CLIMATE = Climate(
    annual_mean_c=10.0, seasonal_amplitude_c=10.0, daily_amplitude_c=10.0, weather_sd_c=2.0
)
"""Confounded scenario: mean 10 degC, seasons +-10 degC (warmest 19 July), days +-10 degC, weather sd 2."""

DEFAULT_CUTOFF_HZ = 10.0
"""The pre-filter cut-off the study recommends (docs/detection.md says why)."""


@dataclass(frozen=True)
class StudyConfig:
    """Sizes and settings of ``shm-sim study`` (defaults: the issue's reference setting).

    Attributes
    ----------
    days_baseline, trucks_per_day : int
        Healthy baseline length (days) and 5-axle trucks per day.
    healthy_windows, damaged_windows : int
        Windows drawn per window length (healthy: for the false-alarm rate and the DI threshold).
    window_days : tuple of int
        Window lengths, days.
    confounded_window_days : tuple of int
        Window lengths of the confounded scenario (its targets are about one-day windows; the
        longest shows how the rates hold as windows grow).
    n_crossings : int
        Noise-free crossings simulated per (scenario, state): the pool (module ``run``).
    n_noise : int
        Fresh noise draws per crossing.
    noise_relative_to_peak : float
        White strain noise, standard deviation over the record's peak (0.02 = 2 %).
    cutoffs_hz : tuple
        Pre-filter cut-offs compared in the reference scenario (None: unfiltered, the paper's).
    cutoff_hz : float or None
        The cut-off used in the confounded scenario and recommended.
    multiple_presence_share : float
        Share of passages with a second truck (confounded scenario).
    climate : Climate
        Confounded scenario's deck temperature.
    baseline_first_day, window_first_day : float
        Day of the year where the confounded baseline and the windows start.
    seed : int
    workers : int
        Processes that simulate crossings.
    pseudo_windows : int
        Pseudo-windows a score calibration draws from its baseline.
    confounded : bool
        Run the confounded scenario.
    velocity_bin_width_m_s : float
    confounded_vehicles, confounded_two_truck_vehicles : int
        The confounded pool's single-truck and two-truck vehicles, each simulated at every
        temperature of the grid (module ``run``: why a grid).
    temperature_grid_step_c : float
        Spacing of the confounded pool's simulated deck temperatures, degC.
    temperature_bin_width_c : float
        Width of the temperature bins of the temperature-binned score, degC.
    false_alarm_windows : int
        Healthy one-day windows scored against the same baseline, beyond ``healthy_windows``,
        for the false-alarm targets (reference at ``cutoff_hz``, and the same-season confounded
        setting): 2,000 windows expect 5.5 alarms at one a year, too few to tell a rate from it.
    """

    days_baseline: int = 30
    trucks_per_day: int = 300
    healthy_windows: int = 2000
    damaged_windows: int = 200
    window_days: tuple[int, ...] = (1, 2, 3, 7)
    confounded_window_days: tuple[int, ...] = (1, 7)
    n_crossings: int = 700
    n_noise: int = 8
    noise_relative_to_peak: float = 0.02
    cutoffs_hz: tuple[float | None, ...] = (None, 5.0, 10.0, 20.0)
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ
    multiple_presence_share: float = 0.05
    climate: Climate = STUDY_CLIMATE
    baseline_first_day: float = 75.0
    window_first_day: float = 190.0
    seed: int = 0
    workers: int = 2
    pseudo_windows: int = 2000
    confounded: bool = True
    velocity_bin_width_m_s: float = 0.3
    confounded_vehicles: int = 100
    confounded_two_truck_vehicles: int = 6
    temperature_grid_step_c: float = 5.0
    temperature_bin_width_c: float = 2.0
    false_alarm_windows: int = 50_000

    def __post_init__(self) -> None:
        if (
            min(self.days_baseline, self.trucks_per_day, self.healthy_windows, self.n_crossings, self.n_noise)
            < 1
        ):
            raise ValueError("sizes must be positive")
        if self.damaged_windows < 1 or not self.window_days or not self.confounded_window_days:
            raise ValueError("need damaged windows and window lengths")
        if self.cutoff_hz not in self.cutoffs_hz:
            raise ValueError("cutoff_hz must be one of cutoffs_hz")

    @classmethod
    def quick(cls, **changes: object) -> StudyConfig:
        """A reduced run (``--quick``): minutes become seconds, figures become rough."""
        base = cls(
            days_baseline=10,
            trucks_per_day=100,
            healthy_windows=300,
            damaged_windows=60,
            n_crossings=120,
            n_noise=4,
            cutoffs_hz=(None, 10.0),
            pseudo_windows=200,
            confounded_window_days=(1,),
            confounded_vehicles=8,
            confounded_two_truck_vehicles=2,
            temperature_grid_step_c=5.0,
            temperature_bin_width_c=4.0,
            false_alarm_windows=500,
        )
        return replace(base, **changes)  # type: ignore[arg-type]
