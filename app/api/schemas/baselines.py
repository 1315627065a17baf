"""Baseline schemas (``/v1/bridges/{bridge_id}/baselines``)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from app.api.schemas.common import NAME_PATTERN, RequestModel, UtcDatetime

BaselineName = Annotated[
    str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200, pattern=NAME_PATTERN)
]
VehicleClass = Annotated[str, StringConstraints(pattern=r"^[0-9]+(\+[0-9]+)*$", max_length=64)]


class BaselineCreate(RequestModel):
    """Build the healthy DAF-velocity pattern of [start, end) from its processed passages."""

    name: BaselineName
    start: UtcDatetime = Field(strict=False, description="Period start, ISO 8601 with a zone.")
    end: UtcDatetime = Field(strict=False, description="Period end (exclusive).")
    vehicle_class: VehicleClass | None = Field(
        default=None, description='Axle-group pattern, e.g. "1+1+3"; default: the most frequent.'
    )
    activate: bool = Field(
        default=False, description="Make it the active baseline and recompute every window's DI."
    )


class BaselineBinRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    sensor_code: str
    group: str
    velocity_bin: int
    speed_low_m_s: float
    speed_high_m_s: float
    count: int
    mean_daf: float
    std_daf: float


class ScoreCalibrationRead(BaseModel):
    """The damage score's healthy distribution, measured on the baseline's own passages."""

    model_config = ConfigDict(from_attributes=True)

    calibrated: bool = Field(
        description="Enough pseudo-windows were drawn; false: the score uses the independent-cells "
        "model (too few passages to split), and threshold 'auto' rules wait."
    )
    mean_z2: float | None = Field(description="E[Q] per cell in healthy pseudo-windows (1: ideal).")
    dispersion: float | None = Field(
        description="Var[Q] / (2 per cell): 1 for independent sensors, larger when they move together."
    )
    third_cumulant: float | None = Field(
        default=None,
        description="Third cumulant of Q / (8 per cell): 1 for independent sensors; with it the score "
        "reads Q's heavier upper tail (null: calibrated before it was measured, two cumulants used).",
    )
    tail_guard: float | None = Field(
        default=None,
        description="Q is divided by it before its tail is read (at least 1): with 95 % confidence it "
        "holds this baseline's false-alarm rate to the stated one despite the baseline's own sampling "
        "error (null: calibrated before the guard existed, read as 1).",
    )
    temperature_bin_width_c: float | None = Field(
        default=None,
        description="The cells were split into temperature bins of this width (degC), each standardised "
        "by its own baseline sd (the bridge's setting when calibrated); null: velocity cells, each "
        "sensor's pooled sd.",
    )
    n_pseudo_windows: int = Field(description="Healthy pseudo-windows drawn from the baseline's passages.")
    passages_per_window: int = Field(description="Passages per pseudo-window: the bridge's usual window.")
    false_alarms_per_year: float = Field(description="Stated false-alarm rate per bridge-year.")
    false_alarm_probability_per_window: float = Field(description="The same, per window of window_s.")
    threshold: float | None = Field(
        description="Damage score above which a healthy window alarms at that rate (what 'auto' uses)."
    )


class BaselineRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    bridge_id: int
    name: str
    start: datetime
    end: datetime
    vehicle_class: str
    n_passages: int
    n_bins: int
    active: bool
    created_at: datetime
    calibration: ScoreCalibrationRead


class BaselineDetail(BaselineRead):
    bins: list[BaselineBinRead]
