"""Registering and reading bridges: the rules beyond single-field validation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.analysis.f1_bridge import (
    F1_ESTIMATE_MAX_RELATIVE_SE,
    F1_ESTIMATE_MIN_PASSAGES,
    F1_MEASURED_MIN_PASSAGES,
    F1_MEASURED_PASSAGES,
    F1_MISMATCH_FRACTION,
    MeasuredF1,
    measured_against,
    startup_estimate,
)
from app.clock import utc_now
from app.config import Settings
from app.db.models import Baseline, Bridge, F1Source, Sensor
from app.db.repositories import bridges as repo
from app.errors import Conflict, ExistingResource, InvalidInput, NotFound, field_error

__all__ = [
    "F1_ESTIMATE_MAX_RELATIVE_SE",
    "F1_ESTIMATE_MIN_PASSAGES",
    "F1_MEASURED_MIN_PASSAGES",
    "F1_MEASURED_PASSAGES",
    "F1_MISMATCH_FRACTION",
    "MAX_F1_HZ",
    "MIN_F1_HZ",
    "F1Estimation",
    "MeasuredF1",
    "create_bridge",
    "f1_estimation",
    "list_bridges",
    "measured_f1",
    "require_bridge",
    "settle_f1_estimate",
]

#: Plausible first natural frequencies; a value outside is a typo (rad/s for Hz), not a bridge.
MIN_F1_HZ = 0.1
MAX_F1_HZ = 100.0

#: The highest pre-filter cut-off taken, Hz: half the fastest sampling rate a passage may have
#: (`app.api.schemas.passages.MAX_SAMPLING_RATE_HZ`, 100 kHz); a higher one no passage could honour.
MAX_PREFILTER_CUTOFF_HZ = 50_000.0
#: The cut-off the detection study recommends (docs/detection.md: 10 Hz, about 2.4 f1 on the
#: paper's 4.24 Hz deck); not applied by default, so that a bridge keeps the paper's DAF unless
#: its operator chooses the filter.
RECOMMENDED_PREFILTER_CUTOFF_HZ = 10.0

# A bridge's f1 from its passages (`app.analysis.f1_bridge`): registered without f1_hz, it
# estimates f1 from its first passages (at least F1_ESTIMATE_MIN_PASSAGES with an f1, relative
# standard error at most F1_ESTIMATE_MAX_RELATIVE_SE) before any DAF is computed; with one, the
# latest F1_MEASURED_PASSAGES are compared with it (a mismatch beyond F1_MISMATCH_FRACTION).


class SensorPlacement(Protocol):
    """A strain gauge: deck coordinates (x along the span from the entry support, y across)."""

    @property
    def code(self) -> str: ...
    @property
    def x_m(self) -> float: ...
    @property
    def y_m(self) -> float: ...
    @property
    def group(self) -> str: ...


class BridgeRegistration(Protocol):
    """A bridge to register, its single fields valid; defaults unset are None."""

    @property
    def name(self) -> str: ...
    @property
    def span_m(self) -> float: ...
    @property
    def width_m(self) -> float: ...
    @property
    def f1_hz(self) -> float | None: ...  # None: estimate it from the first passages
    @property
    def window_s(self) -> int: ...
    @property
    def velocity_bin_m_s(self) -> float: ...
    @property
    def min_passages_per_bin(self) -> int | None: ...
    @property
    def min_dynamic_increment(self) -> float | None: ...
    @property
    def prefilter_cutoff_hz(self) -> float | None: ...
    @property
    def temperature_bin_width_c(self) -> float | None: ...
    @property
    def sensors(self) -> Sequence[SensorPlacement]: ...


def prefilter_errors(cutoff_hz: float | None, f1_hz: float | None) -> list[dict[str, Any]]:
    """A field error for a cut-off at or below the bridge's f1 (none while f1 is being estimated:
    the rule then waits for the estimate, which this check does not see).

    Why: the DAF measures the dynamic response, which lives at f1 and above; a low-pass at or
    under f1 removes it and drives every DAF towards 1. The study's cut-offs are 1.2 to 4.7 f1.
    (The upper bound, the Nyquist frequency of the passages, is checked against their sampling
    rates: at ingestion, and against the stored passages when the cut-off changes.)
    """
    if cutoff_hz is None or f1_hz is None or cutoff_hz > f1_hz:
        return []
    return [
        field_error(
            ["body", "prefilter_cutoff_hz"],
            f"must be above the bridge's f1 ({f1_hz:g} Hz): a lower cut-off removes the dynamic "
            f"response the DAF measures (recommended: {RECOMMENDED_PREFILTER_CUTOFF_HZ:g} Hz, "
            "about 2.4 f1, docs/detection.md)",
            "prefilter_below_f1",
        )
    ]


def layout_errors(body: BridgeRegistration) -> list[dict[str, Any]]:
    """Field errors for duplicate sensor codes and sensors off the deck."""
    errors: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    for index, sensor in enumerate(body.sensors):
        loc: list[str | int] = ["body", "sensors", index]
        if sensor.code in seen:
            errors.append(
                field_error(
                    [*loc, "code"],
                    f"duplicate sensor code (also at index {seen[sensor.code]})",
                    "duplicate_code",
                )
            )
        seen.setdefault(sensor.code, index)
        if sensor.x_m > body.span_m:
            errors.append(
                field_error(
                    [*loc, "x_m"], f"outside the deck: x_m must be <= span_m ({body.span_m})", "off_deck"
                )
            )
        if sensor.y_m > body.width_m:
            errors.append(
                field_error(
                    [*loc, "y_m"], f"outside the deck: y_m must be <= width_m ({body.width_m})", "off_deck"
                )
            )
    return errors


def is_same_registration(existing: Bridge, body: BridgeRegistration, settings: Settings) -> bool:
    """Whether ``body`` registers exactly ``existing`` again (a client's retry)."""
    wanted = _new_bridge(body, settings)
    fields = (
        "span_m",
        "width_m",
        "window_s",
        "velocity_bin_m_s",
        "min_passages_per_bin",
        "min_dynamic_increment",
        "prefilter_cutoff_hz",
        "temperature_bin_width_c",
    )
    sensors = [(s.code, s.x_m, s.y_m, s.group) for s in body.sensors]
    return (
        all(getattr(existing, f) == getattr(wanted, f) for f in fields)
        # The f1 as registered: a bridge registered without one and since estimated is still
        # the same registration, one whose f1 was set later (`shm reprocess --f1-hz`) is not.
        and registered_f1_hz(existing) == body.f1_hz
        and [(s.code, s.x_m, s.y_m, s.sensor_group) for s in existing.sensors] == sensors
    )


def create_bridge(session: Session, body: BridgeRegistration, settings: Settings) -> tuple[Bridge, bool]:
    """Insert a bridge and its sensors; return it and whether it is new.

    The same registration again returns the stored bridge (a retry); another one
    under a taken name is a 409; a bad layout a 422.
    """
    errors = layout_errors(body)
    if errors:
        raise InvalidInput(f"{len(errors)} sensor(s) failed validation; see 'errors'.", errors=errors)
    errors = prefilter_errors(body.prefilter_cutoff_hz, body.f1_hz)
    if errors:
        raise InvalidInput("The pre-filter cut-off failed validation; see 'errors'.", errors=errors)
    existing = repo.get_bridge_by_name(session, body.name)
    if existing is not None:
        if is_same_registration(existing, body, settings):
            return existing, False
        raise _name_taken(existing)
    bridge = _new_bridge(body, settings)
    sensors = [
        Sensor(code=s.code, position=i, x_m=s.x_m, y_m=s.y_m, sensor_group=s.group)
        for i, s in enumerate(body.sensors)
    ]
    try:
        with session.begin_nested():
            return repo.add_bridge(session, bridge, sensors), True
    except IntegrityError:
        # Another request registered the same name between our check and our insert.
        existing = repo.get_bridge_by_name(session, body.name)
        if existing is None:
            raise
        if is_same_registration(existing, body, settings):
            return existing, False
        raise _name_taken(existing) from None


def registered_f1_hz(bridge: Bridge) -> float | None:
    """The f1 the bridge was given (None when it was registered without one and estimates it)."""
    return bridge.f1_hz if bridge.f1_source == F1Source.REGISTERED else None


def _new_bridge(body: BridgeRegistration, settings: Settings) -> Bridge:
    now = utc_now()
    registered = body.f1_hz is not None
    return Bridge(
        name=body.name,
        span_m=body.span_m,
        width_m=body.width_m,
        f1_hz=body.f1_hz,
        f1_source=F1Source.REGISTERED if registered else F1Source.ESTIMATING,
        f1_since=now if registered else None,
        window_s=body.window_s,
        velocity_bin_m_s=body.velocity_bin_m_s,
        min_passages_per_bin=(
            body.min_passages_per_bin
            if body.min_passages_per_bin is not None
            else settings.default_min_passages_per_bin
        ),
        min_dynamic_increment=(
            body.min_dynamic_increment
            if body.min_dynamic_increment is not None
            else settings.default_min_dynamic_increment
        ),
        prefilter_cutoff_hz=body.prefilter_cutoff_hz,
        temperature_bin_width_c=body.temperature_bin_width_c,
        created_at=now,
    )


def _name_taken(existing: Bridge) -> Conflict:
    return Conflict(
        f"Another bridge is registered under that name (id {existing.id}); "
        "sending the same registration again returns the stored bridge.",
        errors=[field_error(["body", "name"], "name already registered", "duplicate_name")],
        existing=ExistingResource("bridge", existing.id),
    )


class BridgeSettingsUpdate(Protocol):
    """The settings a PATCH of a bridge may change, each single field valid."""

    @property
    def prefilter_cutoff_hz(self) -> float | None: ...


def update_bridge(
    session: Session, bridge_id: int, changes: BridgeSettingsUpdate, fields_set: set[str], now: datetime
) -> Bridge:
    """Change the bridge's settings named in ``fields_set``; return the bridge.

    ``prefilter_cutoff_hz`` (None: no filter) must be above f1, and every stored passage must be
    sampled fast enough for it (else a 422 naming how many are not and the slowest rate: a
    reprocess would reject them). A change while the bridge has passages marks its derived data
    stale (``prefilter_changed_at``): passages already processed keep the DAFs of the old
    cut-off until `shm reprocess` rebuilds them all with the new one, which clears the mark.
    The bridge row is locked first, the writers' order.
    """
    bridge = repo.lock_bridge(session, bridge_id)
    if bridge is None:
        raise NotFound(f"No bridge with id {bridge_id}.")
    if "prefilter_cutoff_hz" not in fields_set:
        return bridge
    cutoff_hz = changes.prefilter_cutoff_hz
    errors = prefilter_errors(cutoff_hz, bridge.f1_hz)
    if cutoff_hz is not None and not errors:
        count, slowest = repo.passages_sampled_at_or_below(session, bridge_id, 2.0 * cutoff_hz)
        if count:
            errors.append(
                field_error(
                    ["body", "prefilter_cutoff_hz"],
                    f"{count} stored passage(s) are sampled at {2 * cutoff_hz:g} Hz or slower (slowest "
                    f"{slowest:g} Hz, Nyquist {(slowest or 0.0) / 2:g} Hz) and cannot honour it",
                    "above_passage_nyquist",
                )
            )
    if errors:
        raise InvalidInput("The pre-filter cut-off failed validation; see 'errors'.", errors=errors)
    if cutoff_hz != bridge.prefilter_cutoff_hz:
        if repo.has_passages(session, bridge_id):
            bridge.prefilter_changed_at = now
        bridge.prefilter_cutoff_hz = cutoff_hz
        session.flush()
    return bridge


def require_bridge(session: Session, bridge_id: int, *, with_sensors: bool = True) -> Bridge:
    """The bridge or `NotFound`; ``with_sensors=False`` for a use that reads no sensor."""
    bridge = repo.get_bridge(session, bridge_id, with_sensors=with_sensors)
    if bridge is None:
        raise NotFound(f"No bridge with id {bridge_id}.")
    return bridge


def require_bridge_with_active_baseline(session: Session, bridge_id: int) -> tuple[Bridge, Baseline | None]:
    """The bridge, without its sensors, and its active baseline, in one query; or `NotFound`."""
    found = repo.get_bridge_with_active_baseline(session, bridge_id)
    if found is None:
        raise NotFound(f"No bridge with id {bridge_id}.")
    return found


def list_bridges(
    session: Session, *, after_id: int | None, limit: int, only_ids: frozenset[int] | None = None
) -> list[Bridge]:
    """Bridges by id; ``only_ids`` (a key's scope) restricts them, None meaning all."""
    return repo.list_bridges(session, after_id=after_id, limit=limit, only_ids=only_ids)


def measured_f1(session: Session, bridge: Bridge) -> MeasuredF1 | None:
    """The f1 measured over the bridge's latest passages, against the one in use.

    None while too few passages have one, and while the bridge is still estimating its f1
    (`f1_estimation` reports that). Read-side only: it never changes the f1 in use.
    """
    if bridge.f1_hz is None:
        return None
    return measured_against(repo.recent_passage_f1(session, bridge.id, F1_MEASURED_PASSAGES), bridge.f1_hz)


@dataclass(frozen=True)
class F1Estimation:
    """A bridge's start-up f1 estimate: in progress, or the one fixed (``f1_source`` estimated)."""

    f1_hz: float | None  # the aggregate so far, or the fixed estimate
    standard_error_hz: float | None
    count: int  # passages with an f1 so far (estimating), or those the fixed estimate used
    passages_awaiting: int  # passages held for it (their DAF waits); 0 once fixed
    stable: bool


def f1_estimation(session: Session, bridge: Bridge) -> F1Estimation | None:
    """The start-up estimate of a bridge registered without f1_hz; None for a registered f1."""
    if bridge.f1_source == F1Source.ESTIMATED:
        return F1Estimation(
            bridge.f1_hz, bridge.f1_estimate_standard_error_hz, bridge.f1_estimate_count or 0, 0, True
        )
    if bridge.f1_source != F1Source.ESTIMATING:
        return None
    estimates, awaiting = repo.awaiting_f1_estimates(session, bridge.id)
    current = startup_estimate(estimates)
    return F1Estimation(current.f1_hz, current.standard_error_hz, current.n_estimates, awaiting, False)


def settle_f1_estimate(
    session: Session, bridge_id: int, now: datetime, *, f1_in_use_hz: float | None = None
) -> bool:
    """Fix a bridge's f1 from its held passages once the estimate is stable; return whether it did.

    Run by the worker's write, holding the bridge row exclusively (see
    `app.db.repositories.windows.share_bridges`), after storing its batch. When the estimate is
    stable the bridge takes it (``f1_source`` estimated, since `now`) and every passage held for
    it, or claimed meanwhile by a worker that saw no f1, goes back to the queue to be processed
    in full with that f1: none is lost, and every DAF uses the one f1.

    `f1_in_use_hz` is the bridge's f1 as read under that lock. Fixing an f1 (here, or
    `shm reprocess --f1-hz`) clears the claims of the passages then claimed, so their results
    are dropped; but a claim that committed between the fix's re-queue and its commit read the
    bridge before the fix (no f1) and holds passages that nothing cleared. Its write then finds
    an f1 in use here, and queues the passages it just held again, rather than leave them
    waiting for an estimate that will not come.
    """
    if f1_in_use_hz is not None:
        repo.requeue_for_f1(session, bridge_id, claimed_too=False)
        return False
    estimates, _ = repo.awaiting_f1_estimates(session, bridge_id)
    estimate = startup_estimate(estimates)
    if not estimate.stable or estimate.f1_hz is None or estimate.standard_error_hz is None:
        return False
    repo.fix_estimated_f1(session, bridge_id, estimate.f1_hz, estimate.standard_error_hz, estimate.count, now)
    repo.requeue_for_f1(session, bridge_id)
    return True
