"""What a passage must be before it is stored: its shape, its checks, its fingerprint.

A validated passage arrives as any object with the attributes of :class:`PassageInput`
(the API's request model is one); the checks here are the ones that need more than one
field or the bridge's sensors, and they name the offending fields as the field checks do.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime, timedelta
from typing import Any, Protocol

import numpy as np
import orjson

from app.analysis.prefilter import min_samples_to_filter
from app.analysis.static_estimate import filter_span_samples
from app.errors import MAX_REPORTED_ERRORS, field_error

#: Fewer samples than this is no record: a peak and a static estimate need at least two.
MIN_SAMPLES_PER_TRACE = 2

#: A passage measured more than this far in the future is a clock error at the vendor.
MAX_FUTURE_S = 300.0

#: The vendor's scalar fields, stored as sent and covered by the fingerprint.
VENDOR_SCALAR_FIELDS = (
    "speed_m_s",
    "axle_weights_kn",
    "axle_spacings_m",
    "sampling_rate_hz",
    "temperature_c",
    "lane",
    "multiple_presence",
)


class PassageInput(Protocol):
    """A passage whose single fields are valid (types, ranges, an aware UTC time)."""

    @property
    def passage_id(self) -> str: ...
    @property
    def measured_at(self) -> datetime: ...
    @property
    def speed_m_s(self) -> float: ...
    @property
    def axle_weights_kn(self) -> Sequence[float]: ...
    @property
    def axle_spacings_m(self) -> Sequence[float]: ...
    @property
    def sampling_rate_hz(self) -> float: ...
    @property
    def strain_microstrain(self) -> Mapping[str, Sequence[float]]: ...
    @property
    def temperature_c(self) -> float | None: ...
    @property
    def lane(self) -> int | None: ...
    @property
    def multiple_presence(self) -> bool: ...


def vendor_scalars(body: PassageInput) -> dict[str, Any]:
    """The vendor's scalar fields by name (lists copied), as stored."""
    values = {name: getattr(body, name) for name in VENDOR_SCALAR_FIELDS}
    values["axle_weights_kn"] = list(body.axle_weights_kn)
    values["axle_spacings_m"] = list(body.axle_spacings_m)
    return values


def canonical_digest(body: PassageInput, sensor_codes: Sequence[str], strain: np.ndarray) -> str:
    """SHA-256 (hex) of the validated body in canonical form.

    The scalar fields go in as JSON with sorted keys (time in UTC, defaults filled in), then the
    traces' values exactly as parsed, in the bridge's sensor order, so neither key order nor
    number spelling (``22`` or ``22.0``) changes the digest.

    The values are hashed in the narrowest form that holds them exactly (`narrowest_exact`):
    as float32 when every one is a float32 value, else as float64. A ``f32le-base64`` trace is
    always the former and is hashed as received, with no widening copy and half the bytes
    (`bench/bench_ingest.py --baseline-rev`); a JSON number is parsed to the nearest float64. The
    trace encoding (``strain_encoding``) is not hashed, only the values, so the two bodies
    digest equal exactly when every JSON number is itself a float32 value, e.g. written as
    ``repr(float(np.float32(x)))`` (``0.1`` in JSON is the double nearest 0.1, not the float32
    nearest it, so it digests differently from a base64 trace holding ``np.float32(0.1)``: a
    vendor that switches encoding between retries of the same passage gets 409 unless its JSON
    held float32 values). The byte count tells the two forms apart, since the sensor codes and
    ``n_samples`` are hashed.

    Parameters
    ----------
    body : PassageInput
    sensor_codes : sequence of str
        Codes present, in the bridge's order; the row order of `strain`.
    strain : ndarray, shape (n_sensors, n_samples), float32 or float64
    """
    return values_digest(body, sensor_codes, narrowest_exact(strain))


def float64_digest(body: PassageInput, sensor_codes: Sequence[str], strain: np.ndarray) -> str:
    """The fingerprint of passages stored before `canonical_digest` hashed float32 values as
    such: the values always widened to float64. Differs from it only when every value is a
    float32 value; a retry of such a passage is recognised by it."""
    return values_digest(body, sensor_codes, np.asarray(strain, dtype="<f8"))


def narrowest_exact(strain: np.ndarray) -> np.ndarray:
    """`strain` as little-endian float32 when that holds every value exactly, else float64."""
    if strain.dtype == np.float32:
        return strain.astype("<f4", copy=False)
    # The first trace decides most JSON bodies (decimal readings are rarely float32 values)
    # before the whole array is narrowed.
    first = strain[:1]
    if strain.size and np.array_equal(first.astype("<f4"), first):
        narrow = strain.astype("<f4")
        if np.array_equal(narrow, strain):
            return narrow
    return strain.astype("<f8", copy=False)


def values_digest(body: PassageInput, sensor_codes: Sequence[str], values: np.ndarray) -> str:
    """`canonical_digest` of values already in the form to hash (`narrowest_exact`'s, or
    float64 for `float64_digest`), for a caller that needs that form itself."""
    scalars = {
        **vendor_scalars(body),
        "passage_id": body.passage_id,
        "measured_at": body.measured_at.astimezone(UTC),
        "sensor_codes": list(sensor_codes),
        "n_samples": int(values.shape[1]),
    }
    digest = hashlib.sha256(orjson.dumps(scalars, option=orjson.OPT_SORT_KEYS))
    digest.update(np.ascontiguousarray(values).data)  # hashed in place, not copied
    return digest.hexdigest()


def min_samples_per_trace(
    sampling_rate_hz: float, f1_hz: float | None, prefilter_cutoff_hz: float | None = None
) -> int:
    """The shortest trace the analysis takes: one filter span ``p * T1`` (and at least 2).

    The worker's moving average spans ``sampling_rate_hz / f1_hz`` samples rounded to the nearest
    odd count (`app.analysis.static_estimate.filter_span_samples`) and refuses a shorter record;
    refusing it here answers the vendor at once instead of after three processing attempts.
    With a pre-filter, also the shortest record it filters (`min_samples_to_filter`).
    """
    floor = MIN_SAMPLES_PER_TRACE if prefilter_cutoff_hz is None else min_samples_to_filter()
    if f1_hz is None:
        return floor
    return max(floor, filter_span_samples(sampling_rate_hz, f1_hz))


def prefilter_rate_error(sampling_rate_hz: float, prefilter_cutoff_hz: float | None) -> dict[str, Any] | None:
    """A field error when the sampling rate cannot honour the bridge's pre-filter cut-off.

    Why refuse at ingestion rather than store and skip the filter: the cut-off is applied to every
    passage of the bridge so that baselines and windows are comparable; a passage that cannot be
    filtered (its Nyquist frequency at or under the cut-off) would carry a DAF of another method
    into them. Refusing names the reason to the vendor at once.
    """
    if prefilter_cutoff_hz is None or sampling_rate_hz > 2.0 * prefilter_cutoff_hz:
        return None
    return field_error(
        ["body", "sampling_rate_hz"],
        f"{sampling_rate_hz:g} Hz sampling (Nyquist {sampling_rate_hz / 2:g} Hz) cannot honour the "
        f"bridge's pre-filter cut-off of {prefilter_cutoff_hz:g} Hz: sample faster than "
        f"{2 * prefilter_cutoff_hz:g} Hz",
        "below_prefilter_nyquist",
    )


def cross_field_errors(
    body: PassageInput,
    registered_codes: Sequence[str],
    max_samples: int,
    now: datetime,
    f1_hz: float | None = None,
    prefilter_cutoff_hz: float | None = None,
) -> list[dict[str, Any]]:
    """Errors that need more than one field or the bridge: spacings, time, sensors, lengths.

    With the bridge's `f1_hz`, a trace shorter than one filter span is an error naming the
    minimum (`min_samples_per_trace`); with its pre-filter cut-off, a sampling rate whose Nyquist
    frequency is not above it (`prefilter_rate_error`).
    """
    errors: list[dict[str, Any]] = []
    n_axles = len(body.axle_weights_kn)
    if len(body.axle_spacings_m) != n_axles - 1:
        errors.append(
            field_error(
                ["body", "axle_spacings_m"],
                f"{n_axles} axle weight(s) need {n_axles - 1} spacing(s), got {len(body.axle_spacings_m)}",
                "axle_count_mismatch",
            )
        )
    if body.measured_at > now + timedelta(seconds=MAX_FUTURE_S):
        errors.append(
            field_error(["body", "measured_at"], f"more than {MAX_FUTURE_S:.0f} s in the future", "in_future")
        )
    rate_error = prefilter_rate_error(body.sampling_rate_hz, prefilter_cutoff_hz)
    if rate_error is not None:
        errors.append(rate_error)
    min_samples = min_samples_per_trace(body.sampling_rate_hz, f1_hz, prefilter_cutoff_hz)
    errors.extend(trace_errors(body.strain_microstrain, registered_codes, max_samples, min_samples, f1_hz))
    return errors


def trace_errors(
    strain: Mapping[str, Sequence[float]],
    registered_codes: Sequence[str],
    max_samples: int,
    min_samples: int = MIN_SAMPLES_PER_TRACE,
    f1_hz: float | None = None,
) -> list[dict[str, Any]]:
    """Unknown codes, no known code, empty, too short, too long or unequal traces."""
    loc = ["body", "strain_microstrain"]
    registered = set(registered_codes)
    unknown = [code for code in strain if code not in registered]
    errors = [
        field_error([*loc, code], "unknown sensor code for this bridge", "unknown_sensor")
        for code in unknown[:MAX_REPORTED_ERRORS]
    ]
    if len(unknown) == len(strain):
        errors.append(field_error(loc, "no trace of a registered sensor", "no_known_sensor"))
        return errors
    lengths = {code: len(series) for code, series in strain.items() if code in registered}
    usual, _ = Counter(lengths.values()).most_common(1)[0]
    for code, length in lengths.items():
        if length == 0:
            errors.append(field_error([*loc, code], "empty trace", "empty_trace"))
        elif length > max_samples:
            errors.append(
                field_error(
                    [*loc, code], f"{length} samples, over the limit of {max_samples}", "too_many_samples"
                )
            )
        elif length < min_samples:
            why = f"one filter span (p / f1 at {f1_hz:g} Hz)" if f1_hz is not None else "two samples"
            errors.append(
                field_error(
                    [*loc, code],
                    f"{length} samples, under the minimum of {min_samples}: {why}",
                    "too_few_samples",
                )
            )
        elif length != usual:
            errors.append(
                field_error(
                    [*loc, code], f"{length} samples where the other traces have {usual}", "unequal_length"
                )
            )
    return errors


def no_response_errors(strain: np.ndarray) -> list[dict[str, Any]]:
    """An error when every trace is constant (all zero, or each stuck at one value).

    Such a passage recorded no strain at all: it can have no DAF and no f1, now or on any
    reprocessing, so the vendor is told at once (a logger or acquisition fault) instead of the
    passage ending ``processed`` with nothing in it. One dead gauge among live ones is data: that
    passage is accepted and the gauge's DAF is null with its reason (``daf_reason``).

    Parameters
    ----------
    strain : ndarray, shape (n_sensors, n_samples), float32 or float64
        In either precision the range of a trace is 0 exactly when it is constant (the
        difference of two unequal finite floats is never 0, gradual underflow sees to that).
    """
    if strain.size == 0 or np.ptp(strain, axis=1).any():
        return []
    what = "all zero" if not strain.any() else "each constant"
    return [
        field_error(
            ["body", "strain_microstrain"],
            f"every trace is {what}: no strain was recorded, so there is no DAF to compute",
            "no_dynamic_response",
        )
    ]
