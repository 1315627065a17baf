"""Passage schemas (``/v1/bridges/{bridge_id}/passages``, ``/v1/passages/{id}``).

Checks that need one field only live here (types, ranges); checks across fields or against
the bridge (equal trace lengths, known sensor codes, spacings = weights - 1, not in the
future) live in `app.services.ingestion`, which names the offending fields the same way.
"""

from __future__ import annotations

import binascii
import re
from datetime import datetime
from typing import Annotated, Any, Literal, cast

import numpy as np
import pybase64
from pydantic import BaseModel, BeforeValidator, Field, ValidationError
from pydantic_core import PydanticCustomError

from app.api.schemas.common import (
    CODE_PATTERN,
    MAX_LOC_PART_CHARS,
    Code,
    RequestModel,
    UtcDatetime,
    sanitized_errors,
)
from app.errors import MAX_REPORTED_ERRORS, InvalidInput, field_error
from app.services.passage_input import PassageInput
from app.services.passages import PassageView

#: Physical plausibility limits for one truck passage (DESIGN "Processing a passage", step 1).
MAX_SPEED_M_S = 60.0
MAX_AXLE_WEIGHT_KN = 300.0
MAX_AXLES = 20
MAX_AXLE_SPACING_M = 30.0
MIN_SAMPLING_RATE_HZ = 10.0
MAX_SAMPLING_RATE_HZ = 100_000.0
MIN_TEMPERATURE_C = -60.0
MAX_TEMPERATURE_C = 80.0
MAX_LANE = 99
#: 10^6 microstrain is 100 % strain: anything larger is a unit error, and it keeps every
#: value well inside float32, the storage type.
MAX_ABS_STRAIN_MICROSTRAIN = 1e6

#: Vendor ids: printable ASCII without spaces, as used in URLs and logs.
VendorPassageId = Annotated[str, Field(pattern=r"^[\x21-\x7e]{1,200}$")]
StrainSample = Annotated[float, Field(ge=-MAX_ABS_STRAIN_MICROSTRAIN, le=MAX_ABS_STRAIN_MICROSTRAIN)]


def _iso_text_only(value: object) -> object:
    # Lax datetime parsing would take 1764576902 as epoch seconds; the wire format is ISO 8601.
    if not isinstance(value, str):
        raise PydanticCustomError("iso8601_type", "Input should be an ISO 8601 string with a zone")
    return value


IsoDatetime = Annotated[UtcDatetime, BeforeValidator(_iso_text_only)]
PassageStatus = Literal["queued", "processing", "processed", "rejected", "awaiting_f1"]
#: `reason` of a passage held for its bridge's f1 estimate.
AWAITING_F1_REASON = (
    "its bridge was registered without f1_hz and is still estimating it from its first passages "
    "(see the bridge's f1_estimate); this passage's f1 is measured, its DAF is computed once the "
    "estimate is stable"
)

#: How the traces are written: JSON arrays of numbers, or base64 of little-endian float32.
StrainEncoding = Literal["json", "f32le-base64"]
F32LE_BASE64: StrainEncoding = "f32le-base64"
#: Standard base64 (RFC 4648: ``+/`` alphabet, ``=`` padding, no line breaks); that the decoded
#: bytes are whole float32 values (a multiple of 4) is checked on decoding.
BASE64_PATTERN = r"^(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?$"
Base64Trace = Annotated[
    str,
    Field(
        pattern=BASE64_PATTERN,
        description="base64 of little-endian float32 samples (with strain_encoding f32le-base64).",
    ),
]


class PassageIn(RequestModel):
    """One passage exactly as a WIM vendor sends it."""

    passage_id: VendorPassageId
    # Strict mode would refuse the ISO 8601 string that JSON carries; a zone is required.
    measured_at: IsoDatetime = Field(strict=False, description="ISO 8601 with a zone; stored as UTC.")
    speed_m_s: Annotated[float, Field(gt=0.0, le=MAX_SPEED_M_S)]
    axle_weights_kn: Annotated[
        list[Annotated[float, Field(gt=0.0, le=MAX_AXLE_WEIGHT_KN)]],
        Field(min_length=1, max_length=MAX_AXLES),
    ]
    axle_spacings_m: Annotated[
        list[Annotated[float, Field(gt=0.0, le=MAX_AXLE_SPACING_M)]],
        Field(max_length=MAX_AXLES - 1),
    ]
    sampling_rate_hz: Annotated[float, Field(ge=MIN_SAMPLING_RATE_HZ, le=MAX_SAMPLING_RATE_HZ)]
    strain_encoding: StrainEncoding = Field(
        default="json",
        description=(
            "json: each trace is an array of numbers; f32le-base64: each trace is a base64 string "
            "of little-endian float32 values (4 bytes a sample), decoded without per-sample work."
        ),
    )
    strain_microstrain: dict[Code, list[StrainSample] | Base64Trace] = Field(
        description=(
            "One equal-length series per sensor code, microstrain, tension positive; arrays "
            "of numbers, or base64 strings with strain_encoding f32le-base64."
        )
    )
    temperature_c: Annotated[float, Field(ge=MIN_TEMPERATURE_C, le=MAX_TEMPERATURE_C)] | None = None
    lane: Annotated[int, Field(ge=0, le=MAX_LANE)] | None = None
    multiple_presence: bool = Field(
        default=False, description="Another vehicle was on the span (left out of DI by default)."
    )


class PassageRead(BaseModel):
    """A stored passage, without its traces."""

    id: int
    bridge_id: int
    passage_id: str
    status: PassageStatus
    reason: str | None = Field(
        description="Why processing failed (last error), if it did; why the passage waits, when "
        "awaiting_f1 (its DAF waits for the bridge's f1 estimate)."
    )
    attempts: int
    measured_at: datetime
    received_at: datetime
    speed_m_s: float
    axle_weights_kn: list[float]
    axle_spacings_m: list[float]
    sampling_rate_hz: float
    n_samples: int
    missing_sensors: list[str]
    temperature_c: float | None
    lane: int | None
    multiple_presence: bool
    vehicle_class: str | None
    velocity_bin: int | None
    window_start: datetime | None
    processed_at: datetime | None
    daf: dict[str, float | None] | None = Field(
        description="DAF per sensor code once processed (null where no static response; see daf_reason)."
    )
    daf_reason: str | None = Field(
        default=None,
        description="Once processed, which sensors have no DAF and why (a constant trace, no tension "
        "peak, a static peak too small); null when every sensor has one.",
    )
    f1_hz: float | None = Field(
        default=None,
        description="First natural frequency from the free-vibration tail, Hz; null before "
        "processing or when the tail is too short or too noisy (see f1_reason).",
    )
    f1_standard_error_hz: float | None = Field(default=None, description="Standard error of f1_hz, Hz.")
    f1_quality_db: float | None = Field(
        default=None,
        description="Quality of the tail's fit: output SNR, dB (20 dB and more accepted; pure noise "
        "gives 5-15 dB); null when no fit was made.",
    )
    f1_reason: str | None = Field(default=None, description="Why the passage has no f1_hz, once processed.")


class BatchIn(RequestModel):
    """Body of the batch endpoint; items are validated one by one by the service."""

    passages: list[object] = Field(description="Passage objects; each one succeeds or fails alone.")


class BatchItemResult(BaseModel):
    index: int
    status_code: int
    passage: PassageRead | None = None
    problem: dict[str, object] | None = None


class BatchResult(BaseModel):
    results: list[BatchItemResult]


def passage_read(view: PassageView) -> PassageRead:
    passage = view.passage
    return PassageRead(
        id=passage.id,
        bridge_id=passage.bridge_id,
        passage_id=passage.vendor_passage_id,
        status=passage.status,
        reason=(
            passage.last_error
            if passage.status == "rejected"
            else AWAITING_F1_REASON
            if passage.status == "awaiting_f1"
            else None
        ),
        attempts=passage.attempts,
        measured_at=passage.measured_at,
        received_at=passage.received_at,
        speed_m_s=passage.speed_m_s,
        axle_weights_kn=passage.axle_weights_kn,
        axle_spacings_m=passage.axle_spacings_m,
        sampling_rate_hz=passage.sampling_rate_hz,
        n_samples=passage.n_samples,
        missing_sensors=passage.missing_sensors,
        temperature_c=passage.temperature_c,
        lane=passage.lane,
        multiple_presence=passage.multiple_presence,
        vehicle_class=passage.vehicle_class,
        velocity_bin=passage.velocity_bin,
        window_start=passage.window_start,
        processed_at=passage.processed_at,
        daf=view.daf_by_code,
        daf_reason=passage.daf_reason,
        f1_hz=passage.f1_hz,
        f1_standard_error_hz=passage.f1_standard_error_hz,
        f1_quality_db=passage.f1_quality_db,
        f1_reason=passage.f1_reason,
    )


_CODE = re.compile(CODE_PATTERN)
_TRACES_LOC = ("body", "strain_microstrain")


def _loc_code(code: object) -> str:
    text = str(code)
    return text[:MAX_LOC_PART_CHARS] + "..." if len(text) > MAX_LOC_PART_CHARS else text


def base64_samples_bound(text: str) -> int:
    """The number of float32 samples a base64 trace of ``len(text)`` characters can hold."""
    return (len(text) * 3 // 4) // 4


def decode_f32le_base64(text: str) -> np.ndarray | None:
    """A base64 trace as its float32 values (a read-only view of the decoded bytes), or None if
    malformed. Kept in float32 from here to storage, and fingerprinted as float32
    (`app.services.passage_input.canonical_digest`).

    Malformed: not the canonical standard base64 of its bytes (`BASE64_PATTERN`, with the
    unused bits of the last character zero, as every encoder writes them), or a decoded length
    that is not a multiple of 4 bytes. pybase64's ``b64decode(validate=True)`` refuses any
    character outside the alphabet and misplaced or excess padding (as ``binascii.a2b_base64``
    in strict mode does, at about a thirtieth of its time: SIMD); the length then says whether
    the padding is exactly the one the bytes need, and re-encoding the last partial group (1 or
    2 bytes) whether its unused bits are zero: every whole group of 4 characters is the only
    encoding of its 3 bytes. That is the check of comparing the whole re-encoded text, for a
    fraction of the time. No Python work per sample; a regex match of the pattern would cost
    more than the decoding.

    Returns
    -------
    ndarray, shape (n_samples,), float32, or None
    """
    try:
        raw = pybase64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):  # ValueError: not ASCII
        return None
    if len(raw) % 4 or len(text) != (len(raw) + 2) // 3 * 4:
        return None
    partial = len(raw) % 3
    if partial and binascii.b2a_base64(raw[-partial:], newline=False) != text[-4:].encode("ascii"):
        return None  # unused bits set: not the canonical encoding
    return np.frombuffer(raw, dtype="<f4")


def _finite_within_bound(array: np.ndarray) -> bool:
    """Every value finite and within ``MAX_ABS_STRAIN_MICROSTRAIN`` (two reductions: a NaN
    fails both comparisons, an infinity one), so that the checks naming the first bad sample
    run only for a trace that has one."""
    return array.size == 0 or bool(
        array.min() >= -MAX_ABS_STRAIN_MICROSTRAIN and array.max() <= MAX_ABS_STRAIN_MICROSTRAIN
    )


def _trace_array(
    series: Any, encoding: object, loc: list[Any], errors: list[dict[str, Any]]
) -> np.ndarray | None:
    # The trace as an array (None after appending an error), as the model's types would check it:
    # float64 from JSON numbers, float32 from f32le-base64.
    if encoding == F32LE_BASE64:
        if not isinstance(series, str):
            errors.append(
                field_error(
                    loc, "Input should be a base64 string (strain_encoding is f32le-base64)", "string_type"
                )
            )
            return None
        array = decode_f32le_base64(series)
        if array is None:
            errors.append(
                field_error(
                    loc,
                    "Input should be standard base64 of little-endian float32 (a multiple of 4 bytes)",
                    "base64_f32le",
                )
            )
            return None
        return array  # finite and within the bound: checked by the caller
    if isinstance(series, np.ndarray) and series.dtype == np.float64 and series.ndim == 1:
        return series  # parsed straight into an array (json_body.parse_passage_json)
    if not isinstance(series, list):
        hint = " (a base64 string needs strain_encoding f32le-base64)" if isinstance(series, str) else ""
        errors.append(field_error(loc, f"Input should be a valid list{hint}", "list_type"))
        return None
    if not set(map(type, series)) <= {float, int}:
        index = next(i for i, value in enumerate(series) if type(value) not in (float, int))
        errors.append(field_error([*loc, index], "Input should be a valid number", "float_type"))
        return None
    return np.array(series, dtype=np.float64)


def traces_as_arrays(
    strain: dict[Any, Any], encoding: object = "json"
) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    """The traces of a parsed body as arrays, checked as `PassageIn` would check them.

    Pydantic would build a second list and a float object per sample (about 30 bytes each) to
    check what numpy checks on the array; converting each trace as it comes and dropping its
    list (the parsed dict is updated in place) keeps the memory of an accepted 16 MiB passage
    near twice its size instead of six times. The checks and error types are the model's:
    a code matching ``CODE_PATTERN``, a list, numbers only (no bool, no string), and
    ``|strain| <= MAX_ABS_STRAIN_MICROSTRAIN``; the first bad sample of a trace is named.
    With ``encoding="f32le-base64"`` each trace is a base64 string instead
    (`decode_f32le_base64`; non-finite float32 values are refused).

    Returns
    -------
    arrays : dict of str to ndarray, shape (n_samples,), microstrain
        float64 for JSON numbers, float32 for ``f32le-base64`` (each value exactly as sent)
    errors : list of problem ``errors`` entries (empty when every trace is valid)
    """
    arrays: dict[str, np.ndarray] = {}
    errors: list[dict[str, Any]] = []
    # Decoded traces whose values are still to check: (code, loc, where its error goes).
    unchecked: list[tuple[str, list[Any], int]] = []
    for code, series in list(strain.items()):
        loc = [*_TRACES_LOC, _loc_code(code)]
        if not isinstance(code, str) or not _CODE.match(code):
            errors.append(
                field_error(
                    [*loc, "[key]"],
                    f"String should match pattern '{CODE_PATTERN}'",
                    "string_pattern_mismatch",
                )
            )
        array = _trace_array(series, encoding, loc, errors)
        if array is None:
            continue
        strain[code] = array  # the list goes now, not after every trace is converted
        arrays[code] = array
        unchecked.append((code, loc, len(errors)))
    if _values_all_valid([arrays[code] for code, _, _ in unchecked]):
        return arrays, errors
    for code, loc, position in reversed(unchecked):  # reversed: the earlier positions hold
        error = _value_error(arrays[code], loc)
        if error is not None:
            errors.insert(position, error)
            del arrays[code]
    return arrays, errors


#: Traces of at most this many samples in all are checked as one array (a copy of them): two
#: reductions instead of two a trace, whose call overhead was most of a small trace's check.
_JOINT_CHECK_MAX_SAMPLES = 1 << 18


def _values_all_valid(traces: list[np.ndarray]) -> bool:
    if sum(map(len, traces)) <= _JOINT_CHECK_MAX_SAMPLES:
        return _finite_within_bound(np.concatenate(traces)) if traces else True
    return all(map(_finite_within_bound, traces))


def _value_error(array: np.ndarray, loc: list[Any]) -> dict[str, Any] | None:
    """The error naming a trace's first non-finite or out-of-bound sample, or None."""
    if _finite_within_bound(array):
        return None
    finite = np.isfinite(array)  # only a base64 trace can hold a NaN or an infinity
    if not finite.all():
        index = int(np.flatnonzero(~finite)[0])
        return field_error([*loc, index], "Input should be a finite number", "finite_number")
    index = int(np.flatnonzero(np.abs(array) > MAX_ABS_STRAIN_MICROSTRAIN)[0])
    if array[index] > 0:
        return field_error(
            [*loc, index],
            f"Input should be less than or equal to {MAX_ABS_STRAIN_MICROSTRAIN}",
            "less_than_equal",
        )
    return field_error(
        [*loc, index],
        f"Input should be greater than or equal to {-MAX_ABS_STRAIN_MICROSTRAIN}",
        "greater_than_equal",
    )


def validate_passage(obj: Any) -> PassageInput:
    """A parsed passage body as `PassageIn` whose traces are arrays, float64 from JSON and
    float32 from ``f32le-base64`` (the model's own type for the traces is the wire format's).

    The scalar fields go through the model; the traces through `traces_as_arrays`; errors of
    both are reported together, as one model validation would.
    """
    if not isinstance(obj, dict):
        raise InvalidInput(
            "A passage must be a JSON object.",
            errors=[field_error(["body"], "expected an object", "object_type")],
        )
    strain = obj.get("strain_microstrain")
    arrays: dict[str, np.ndarray] = {}
    errors: list[dict[str, Any]] = []
    total = 0
    if isinstance(strain, dict):
        encoding = obj.get("strain_encoding", "json")
        if encoding in ("json", F32LE_BASE64):
            arrays, trace_problems = traces_as_arrays(strain, encoding)
        else:
            trace_problems = []  # the model names the encoding; the traces cannot be read
        errors.extend(trace_problems)
        total += len(trace_problems)
        scalars = {**obj, "strain_microstrain": {}}
    else:
        scalars = obj  # missing or not an object: the model says so
    try:
        model = PassageIn.model_validate(scalars)
    except ValidationError as exc:
        errors = sanitized_errors(exc) + errors
        total += exc.error_count()
    if errors:
        shown = errors[:MAX_REPORTED_ERRORS]
        more = "" if total <= len(shown) else f" (the first {len(shown)} are listed)"
        raise InvalidInput(
            f"{total} field(s) failed validation{more}; see 'errors'.", errors=shown, error_count=total
        )
    return cast(PassageInput, model.model_copy(update={"strain_microstrain": arrays}))
