"""Bridge and sensor schemas (``/v1/bridges``)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, Field, StringConstraints

from app.api.schemas.common import NAME_PATTERN, Code, RequestModel
from app.db.models import Bridge
from app.services.bridges import (
    F1_ESTIMATE_MAX_RELATIVE_SE,
    F1_ESTIMATE_MIN_PASSAGES,
    F1_MEASURED_MIN_PASSAGES,
    F1_MEASURED_PASSAGES,
    F1_MISMATCH_FRACTION,
    MAX_F1_HZ,
    MAX_PREFILTER_CUTOFF_HZ,
    MIN_F1_HZ,
    RECOMMENDED_PREFILTER_CUTOFF_HZ,
    F1Estimation,
    MeasuredF1,
)

#: Plausible ranges; a value outside is a typo (mm for m, rad/s for Hz), not a bridge.
MAX_SPAN_M = 5_000.0
MAX_WIDTH_M = 200.0
MIN_WINDOW_S = 60
MAX_WINDOW_S = 366 * 86_400
MAX_VELOCITY_BIN_M_S = 10.0
MAX_SENSORS = 256
#: A bin narrower than half a degree holds too few passages for a cell's own sd; one wider than
#: 20 degC mixes the stiffness of different seasons (docs/detection.md).
MIN_TEMPERATURE_BIN_WIDTH_C = 0.5
MAX_TEMPERATURE_BIN_WIDTH_C = 20.0

BridgeName = Annotated[
    str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200, pattern=NAME_PATTERN)
]


class SensorIn(RequestModel):
    """A strain gauge: deck coordinates (x along the span from the entry support, y across)."""

    code: Code
    x_m: Annotated[float, Field(ge=0.0, le=MAX_SPAN_M, description="Along the span, m.")]
    y_m: Annotated[float, Field(ge=0.0, le=MAX_WIDTH_M, description="Across the deck, m.")]
    group: Code = Field(description='Section the gauge belongs to, e.g. "A", "B", "C".')


PrefilterCutoff = Annotated[
    float,
    Field(
        gt=0.0,
        le=MAX_PREFILTER_CUTOFF_HZ,
        description="Cut-off of the zero-phase low-pass (4th-order Butterworth, forward and backward) "
        "applied to every passage before the static estimate and the peak, Hz; null: none (the "
        "paper's DAF). Above f1, and under the Nyquist frequency of every passage's sampling rate "
        "(a passage sampled at 2 x cut-off or slower is refused with 422). Recommended: "
        f"{RECOMMENDED_PREFILTER_CUTOFF_HZ:g} Hz (about 2.4 f1 on the paper's deck; docs/detection.md).",
    ),
]


class BridgeCreate(RequestModel):
    """Body of ``POST /v1/bridges``. Positions are checked against the deck by the service."""

    name: BridgeName
    span_m: Annotated[float, Field(gt=0.0, le=MAX_SPAN_M)]
    width_m: Annotated[float, Field(gt=0.0, le=MAX_WIDTH_M)]
    f1_hz: Annotated[float, Field(ge=MIN_F1_HZ, le=MAX_F1_HZ)] | None = Field(
        default=None,
        description=f"First natural frequency, Hz. Omitted (or null): the bridge estimates it from "
        f"the free-vibration tails of its first passages (at least {F1_ESTIMATE_MIN_PASSAGES} with "
        f"an f1, relative standard error at most {100 * F1_ESTIMATE_MAX_RELATIVE_SE:g} %); until "
        "then its passages are held (status awaiting_f1) and processed in full once it is stable.",
    )
    window_s: Annotated[int, Field(ge=MIN_WINDOW_S, le=MAX_WINDOW_S)] = 86_400
    velocity_bin_m_s: Annotated[float, Field(gt=0.0, le=MAX_VELOCITY_BIN_M_S)] = 0.3
    min_passages_per_bin: Annotated[int, Field(ge=1, le=1_000_000)] | None = Field(
        default=None, description="Default: SHM_DEFAULT_MIN_PASSAGES_PER_BIN."
    )
    min_dynamic_increment: Annotated[float, Field(gt=0.0, le=10.0)] | None = Field(
        default=None, description="Default: SHM_DEFAULT_MIN_DYNAMIC_INCREMENT."
    )
    prefilter_cutoff_hz: PrefilterCutoff | None = None
    temperature_bin_width_c: (
        Annotated[float, Field(ge=MIN_TEMPERATURE_BIN_WIDTH_C, le=MAX_TEMPERATURE_BIN_WIDTH_C)] | None
    ) = Field(
        default=None,
        description="Split the damage score's cells into bins of the passages' temperature_c of this "
        "width (degC), each cell standardised by its own baseline sd, so a baseline from one season "
        "assesses windows of another only at the temperatures it saw (README, 'Temperature'). Null "
        "(default): velocity cells only. Set at registration; the DI is unaffected.",
    )
    sensors: Annotated[list[SensorIn], Field(min_length=1, max_length=MAX_SENSORS)]


class BridgeUpdate(RequestModel):
    """Body of ``PATCH /v1/bridges/{id}``: the settings that may change after registration."""

    prefilter_cutoff_hz: PrefilterCutoff | None = None


class SensorRead(BaseModel):
    code: str
    x_m: float
    y_m: float
    group: str


class MeasuredF1Read(BaseModel):
    f1_hz: float = Field(description="Robust inverse-variance mean of the latest passages' f1, Hz.")
    standard_error_hz: float
    count: int = Field(description="Passages retained (outliers against the median left out).")
    n_passages: int = Field(
        description=f"Latest passages with an f1 looked at (at most {F1_MEASURED_PASSAGES})."
    )
    difference_percent: float = Field(description="(measured - in use) / in use, percent.")


class F1EstimateRead(BaseModel):
    """The start-up estimate of a bridge registered without f1_hz."""

    state: Literal["estimating", "stable"] = Field(
        description="estimating: not yet stable, passages are held; stable: fixed as the bridge's f1."
    )
    f1_hz: float | None = Field(description="The aggregate so far (or the one fixed), Hz.")
    standard_error_hz: float | None
    count: int = Field(description="Passages with an f1 so far (or that the fixed estimate used).")
    required_count: int = Field(default=F1_ESTIMATE_MIN_PASSAGES, description="Fewest passages with an f1.")
    max_relative_standard_error: float = Field(
        default=F1_ESTIMATE_MAX_RELATIVE_SE, description="Stable at or below this relative standard error."
    )
    passages_awaiting: int = Field(description="Passages held (status awaiting_f1) until it is stable.")


class BridgeRead(BaseModel):
    id: int
    name: str
    span_m: float
    width_m: float
    f1_hz: float | None = Field(
        description="The first natural frequency the MAF uses, Hz (see f1_source); null while the "
        "bridge is still estimating it."
    )
    f1_source: Literal["registered", "estimated", "estimating"] = Field(
        description="registered: sent at registration (or set by shm reprocess --f1-hz); estimated: "
        "measured from the bridge's first passages; estimating: not yet stable, no f1 in use."
    )
    f1_since: datetime | None = Field(description="When the f1 in use was set; null while estimating.")
    f1_estimate: F1EstimateRead | None = Field(
        default=None, description="The start-up estimate, for a bridge registered without f1_hz."
    )
    window_s: int
    velocity_bin_m_s: float
    min_passages_per_bin: int
    min_dynamic_increment: float
    active_baseline_id: int | None
    created_at: datetime
    prefilter_cutoff_hz: float | None = Field(
        description="Zero-phase low-pass cut-off applied before the peak, Hz; null: none."
    )
    temperature_bin_width_c: float | None = Field(
        default=None, description="Width of the damage score's temperature bins, degC; null: none."
    )
    reprocess_required: bool = Field(
        description="True when the pre-filter changed while the bridge had passages: the stored "
        "DAFs, baselines and DI mix cut-offs until `shm reprocess --bridge <id>` rebuilds them "
        "from the raw traces with the current one (exactly), which clears it."
    )
    prefilter_changed_at: datetime | None = Field(
        description="When the pre-filter last changed with passages stored; null once reprocessed."
    )
    sensors: list[SensorRead]
    measured_f1: MeasuredF1Read | None = Field(
        default=None,
        description=f"f1 measured from the free-vibration tails of the latest passages; null until "
        f"{F1_MEASURED_MIN_PASSAGES} have one.",
    )
    f1_mismatch: str | None = Field(
        default=None,
        description=f"Warning when the f1 in use differs from the measured one by more than "
        f"{100 * F1_MISMATCH_FRACTION:g} % (it biases every DAF); null otherwise.",
    )


def f1_estimate_read(estimation: F1Estimation | None) -> F1EstimateRead | None:
    if estimation is None:
        return None
    return F1EstimateRead(
        state="stable" if estimation.stable else "estimating",
        f1_hz=estimation.f1_hz,
        standard_error_hz=estimation.standard_error_hz,
        count=estimation.count,
        passages_awaiting=estimation.passages_awaiting,
    )


def bridge_read(
    bridge: Bridge, measured: MeasuredF1 | None = None, estimation: F1Estimation | None = None
) -> BridgeRead:
    return BridgeRead(
        id=bridge.id,
        name=bridge.name,
        span_m=bridge.span_m,
        width_m=bridge.width_m,
        f1_hz=bridge.f1_hz,
        f1_source=bridge.f1_source,  # the CHECK allows only the three
        f1_since=bridge.f1_since,
        f1_estimate=f1_estimate_read(estimation),
        window_s=bridge.window_s,
        velocity_bin_m_s=bridge.velocity_bin_m_s,
        min_passages_per_bin=bridge.min_passages_per_bin,
        min_dynamic_increment=bridge.min_dynamic_increment,
        active_baseline_id=bridge.active_baseline_id,
        created_at=bridge.created_at,
        prefilter_cutoff_hz=bridge.prefilter_cutoff_hz,
        temperature_bin_width_c=bridge.temperature_bin_width_c,
        reprocess_required=bridge.prefilter_changed_at is not None,
        prefilter_changed_at=bridge.prefilter_changed_at,
        sensors=[SensorRead(code=s.code, x_m=s.x_m, y_m=s.y_m, group=s.sensor_group) for s in bridge.sensors],
        measured_f1=None
        if measured is None
        else MeasuredF1Read(
            f1_hz=measured.f1_hz,
            standard_error_hz=measured.standard_error_hz,
            count=measured.count,
            n_passages=measured.n_passages,
            difference_percent=measured.difference_percent,
        ),
        f1_mismatch=None
        if measured is None or not measured.mismatch
        else (
            f"{bridge.f1_source} f1 {bridge.f1_hz:g} Hz differs from the measured {measured.f1_hz:.4g} Hz by "
            f"{measured.difference_percent:+.1f} % (margin {100 * F1_MISMATCH_FRACTION:g} %): "
            "the MAF span, hence every DAF, is biased; "
            + (
                "check the registration"
                if bridge.f1_source == "registered"
                else "the bridge changed since its estimate (shm reprocess --f1-hz sets a new f1)"
            )
        ),
    )
