"""Damage-index and DAF-pattern schemas."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field


class BaselineRef(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    vehicle_class: str


class WindowRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    window_start: datetime
    window_end: datetime
    di_percent: float | None = Field(
        description="Equation (10) over all sensors, percent; null without baseline or cells."
    )
    di_by_group_percent: dict[str, float | None]
    n_passages: int = Field(description="Passages counted in the window (all classes).")
    n_bins: int = Field(description="Velocity bins that entered the DI.")
    n_cells: int = Field(description="(sensor, bin) cells that entered the DI.")
    coverage: float | None = Field(description="Cells used / usable baseline cells.")
    baseline_id: int | None
    f1_hz: float | None = Field(
        default=None,
        description="First natural frequency of the window, Hz: inverse-variance mean of its "
        "passages' f1 (those the per-passage checks accepted); null when none has one.",
    )
    f1_standard_error_hz: float | None = Field(
        default=None,
        description="Standard error of f1_hz, Hz, widened by the Birge ratio when the passages "
        "scatter more than their own standard errors say.",
    )
    f1_count: int = Field(default=0, description="Passages whose f1 entered f1_hz.")
    mean_temperature_c: float | None = Field(
        default=None, description="Mean temperature of the window's counted passages that state one, degC."
    )
    di_noise_floor_percent: float | None = Field(
        default=None,
        description="The DI a healthy bridge would show with this window's cell counts, percent: "
        "read di_percent against it (noise alone gives the DI this much).",
    )
    damage_score: float | None = Field(
        default=None,
        description="Calibrated damage score: about N(0, 1) on a healthy bridge whatever the traffic "
        "or window length; alarm above damage_score_threshold. Null without baseline or cells.",
    )
    damage_score_p_value: float | None = Field(
        default=None, description="Chance that a healthy window scores at least this high."
    )
    damage_score_threshold: float | None = Field(
        default=None,
        description="The active baseline's calibrated threshold (its false-alarm rate per bridge-year); "
        "null when it has no calibration.",
    )
    damage_score_by_group: dict[str, float | None] = Field(
        default_factory=dict, description="Damage score of each sensor group's cells alone."
    )


class DamageIndexPage(BaseModel):
    bridge_id: int
    baseline: BaselineRef | None = Field(description="The active baseline, against which the DI is stored.")
    min_passages_per_bin: int
    min_dynamic_increment: float
    damage_score_threshold: float | None = Field(
        default=None, description="The active baseline's calibrated damage-score threshold."
    )
    windows: list[WindowRead]
    next: str | None = Field(description="Cursor of the next page (a window start); null on the last.")


class PatternCell(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    sensor_code: str
    group: str
    velocity_bin: int
    speed_low_m_s: float
    speed_high_m_s: float
    count: int
    mean_daf: float | None
    std_daf: float | None
    baseline_count: int
    baseline_mean_daf: float | None
    baseline_std_daf: float | None


class DafPattern(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    bridge_id: int
    start: datetime | None
    end: datetime | None
    vehicle_class: str | None
    baseline: BaselineRef | None
    velocity_bin_m_s: float
    note: str = "Aggregated over whole windows whose start lies in [start, end)."
    cells: list[PatternCell]
