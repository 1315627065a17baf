"""Ingestion of vendor passages: tell a retry from a conflict, store passage + trace.

The order matters for "nothing stored on bad input": every check runs before the first
insert, and the passage row and its trace row go in together (one statement on PostgreSQL; a
batch item in its own savepoint), so a passage lands whole or not at all. The caller's unit of
work commits, before the client is answered; on PostgreSQL a unit that has begun no transaction
when the insert comes (a single passage, its bridge's sensors cached) runs that one statement in
autocommit, its own transaction, committed when it returns (two round trips fewer).

Idempotency: the SHA-256 of a canonical form of the *validated* body (keys sorted, the time in
UTC, defaults filled in, floats as parsed) is stored with the passage. The same
``passage_id`` with the same digest is a retry (the stored passage); with another digest a
conflict. The unique constraint (bridge_id, vendor_passage_id) is the guard when two
copies race: the insert is ``ON CONFLICT DO NOTHING``, so the second copy waits for the first
copy's transaction, inserts nothing, re-reads the winner and answers as for a retry (or a
conflict).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.clock import utc_now
from app.config import Settings
from app.db.models import Passage
from app.db.repositories import bridges as bridges_repo
from app.db.repositories import passages as repo
from app.db.repositories.passages import AsyncPassageWriter, can_insert_without_session
from app.errors import Conflict, ExistingResource, InvalidInput, NotFound, ProblemError, field_error
from app.services.bridges import require_bridge
from app.services.passage_input import (
    PassageInput,
    cross_field_errors,
    float64_digest,
    narrowest_exact,
    no_response_errors,
    values_digest,
    vendor_scalars,
)

TRACE_DTYPE = np.dtype("<f4")  # float32 little-endian: what the analysis reads back


class BridgeGone(NotFound):
    """The bridge was removed between the sensor lookup and the insert."""


@dataclass(frozen=True)
class PreparedPassage:
    """A checked passage, ready to store.

    Attributes
    ----------
    body : PassageInput
    body_sha256 : str
        Digest of the canonical body (hex).
    sensor_codes : tuple of str
        Codes present, in the bridge's sensor order.
    missing_sensors : tuple of str
        Registered codes not sent, in the bridge's order.
    traces_f32 : bytes
        float32 little-endian, row-major, shape (len(sensor_codes), n_samples), microstrain.
    n_samples : int
    values_are_float32 : bool
        Every value as sent is a float32 value: `traces_f32` holds them exactly, and
        `body_sha256` hashed them as float32 (`passage_input.canonical_digest`).
    """

    body: PassageInput
    body_sha256: str
    sensor_codes: tuple[str, ...]
    missing_sensors: tuple[str, ...]
    traces_f32: bytes
    n_samples: int
    values_are_float32: bool

    def fingerprint_matches(self, stored_sha256: str) -> bool:
        """Whether a stored passage's fingerprint is this body's: today's, or the float64 form
        of rows stored before float32 values were hashed as such (`float64_digest`)."""
        if stored_sha256 == self.body_sha256:
            return True
        if not self.values_are_float32:
            return False  # its values were hashed as float64 already: the two forms agree
        traces = np.frombuffer(self.traces_f32, dtype="<f4").reshape(len(self.sensor_codes), self.n_samples)
        return stored_sha256 == float64_digest(self.body, self.sensor_codes, traces)


@dataclass(frozen=True)
class IngestOutcome:
    """The stored passage and whether this request created it or found it (a retry)."""

    passage: Passage
    created: bool


def prepare_passage(
    body: PassageInput,
    registered: Sequence[str],
    max_samples_per_trace: int,
    now: datetime,
    f1_hz: float | None = None,
    prefilter_cutoff_hz: float | None = None,
) -> PreparedPassage:
    """Check one passage against the bridge's sensor codes (in the bridge's order) and, with
    its `f1_hz` and pre-filter cut-off, the shortest record and the lowest sampling rate the
    analysis takes; `InvalidInput` names every bad field."""
    errors = cross_field_errors(body, registered, max_samples_per_trace, now, f1_hz, prefilter_cutoff_hz)
    if errors:
        unknown = [e["loc"][-1] for e in errors if e["type"] == "unknown_sensor"]
        detail = f"{len(errors)} field(s) failed validation; see 'errors'."
        if unknown:
            detail += " Unknown sensor code(s): " + ", ".join(map(str, unknown[:20])) + "."
        raise InvalidInput(detail, errors=errors)
    present = tuple(code for code in registered if code in body.strain_microstrain)
    rows = [body.strain_microstrain[code] for code in present]
    if isinstance(rows[0], np.ndarray):  # the API hands traces over as arrays
        strain = np.stack(rows)  # float64 from JSON, float32 from f32le-base64: each value as sent
    else:
        # fromiter over the chained rows is ~25 % faster than np.array on a list of lists.
        n_samples = len(rows[0])
        strain = np.fromiter(
            itertools.chain.from_iterable(rows), dtype=np.float64, count=len(rows) * n_samples
        ).reshape(len(rows), n_samples)
    if errors := no_response_errors(strain):
        raise InvalidInput("The passage recorded no strain; see 'errors'.", errors=errors)
    values = narrowest_exact(strain)  # hashed in this form (`canonical_digest`), narrowed once
    # Values are bounded (|strain| <= 1e6) by the schema: no float32 overflow.
    traces = values if values.dtype == TRACE_DTYPE else values.astype(TRACE_DTYPE)
    return PreparedPassage(
        body=body,
        body_sha256=values_digest(body, present, values),
        sensor_codes=present,
        missing_sensors=tuple(code for code in registered if code not in body.strain_microstrain),
        traces_f32=traces.tobytes(order="C"),
        n_samples=int(traces.shape[1]),
        values_are_float32=values.dtype == TRACE_DTYPE,
    )


def store_passage(
    session: Session, bridge_id: int, prepared: PreparedPassage, now: datetime
) -> IngestOutcome:
    """Insert a new passage (status queued) or answer for the one already stored under its id."""
    body = prepared.body
    values = _passage_values(bridge_id, prepared, now)
    try:
        new_id = repo.insert_passage_if_new(session, values, prepared.sensor_codes, prepared.traces_f32)
    except IntegrityError as exc:
        # The vendor id cannot collide (ON CONFLICT DO NOTHING): only the bridge's foreign key.
        raise BridgeGone(f"No bridge with id {bridge_id}.") from exc
    if new_id is not None:
        return IngestOutcome(passage=Passage(id=new_id, **values), created=True)
    # The vendor id exists (sent before, or by a concurrent copy that committed first).
    existing = repo.find_by_vendor_id(session, bridge_id, body.passage_id)
    if existing is None:  # pragma: no cover - the conflicting row vanished (bridge deleted)
        raise Conflict(f"Passage {body.passage_id!r} changed concurrently; retry.")
    return _replay(existing, prepared)


def _passage_values(bridge_id: int, prepared: PreparedPassage, now: datetime) -> dict[str, Any]:
    """The columns of a new passage row (without ``id``): queued, no attempt yet."""
    body = prepared.body
    return {
        **vendor_scalars(body),
        "bridge_id": bridge_id,
        "vendor_passage_id": body.passage_id,
        "body_sha256": prepared.body_sha256,
        "measured_at": body.measured_at,
        "received_at": now,
        "n_samples": prepared.n_samples,
        "missing_sensors": list(prepared.missing_sensors),
        "status": "queued",
        "attempts": 0,
    }


def _replay(existing: Passage, prepared: PreparedPassage) -> IngestOutcome:
    if prepared.fingerprint_matches(existing.body_sha256):
        return IngestOutcome(passage=existing, created=False)
    raise Conflict(
        f"Passage {existing.vendor_passage_id!r} was already received with a different body "
        f"(stored as passage {existing.id}).",
        errors=[
            field_error(["body", "passage_id"], "already used with a different body", "passage_conflict")
        ],
        existing=ExistingResource("passage", existing.id),
    )


def registered_codes(session: Session, bridge_id: int) -> list[str]:
    """The bridge's sensor codes in its order; `NotFound` for an unknown bridge."""
    codes = repo.sensor_codes(session, bridge_id)
    if not codes:
        require_bridge(session, bridge_id)  # not found, or a bridge without sensors: nothing can match
    return codes


def bridge_f1_hz(session: Session, bridge_id: int) -> float | None:
    """The bridge's f1 in use; None for an unknown bridge or one still estimating its f1 (then
    only the two-sample minimum applies: a record too short for the f1 found later fails at the
    worker, after its attempts, with that reason)."""
    return bridge_analysis_settings(session, bridge_id)[0]


def bridge_analysis_settings(session: Session, bridge_id: int) -> tuple[float | None, float | None]:
    """The bridge's (f1_hz in use, prefilter_cutoff_hz); (None, None) for an unknown bridge."""
    bridge = bridges_repo.get_bridge(session, bridge_id)
    if bridge is None:
        return None, None
    return (None if bridge.f1_hz is None else float(bridge.f1_hz)), bridge.prefilter_cutoff_hz


#: How long a cached f1 and pre-filter cut-off are trusted, s: `shm reprocess --f1-hz` and a
#: PATCH of the bridge (possibly in another process) change them.
F1_CACHE_TTL_S = 60.0


class SensorCodeCache:
    """Registered sensor codes (and f1) per bridge, kept in the API process.

    Looking them up was a sixth of the CPU of an ingest (measured, bench_ingest). Sensors are
    fixed when a bridge is registered (no endpoint changes or removes them), so a cached list
    cannot go stale through the API; should the bridge row vanish anyway, the passage insert
    fails on its foreign key, the entry is dropped and the client is told the bridge is gone.
    Any future endpoint that edits sensors must call `forget`. f1 (for the shortest record
    taken) can change under `shm reprocess --f1-hz`, and the pre-filter cut-off (for the lowest
    sampling rate taken) under a PATCH of the bridge, so both are re-read after `F1_CACHE_TTL_S`;
    in between, the worker's own checks still refuse a record shorter than the new span or
    sampled too slowly for the new cut-off, with that reason.
    """

    def __init__(self, max_bridges: int = 10_000, f1_ttl_s: float = F1_CACHE_TTL_S) -> None:
        self.max_bridges = max_bridges
        self.f1_ttl_s = f1_ttl_s
        self._codes: dict[int, tuple[str, ...]] = {}
        self._f1: dict[int, tuple[tuple[float | None, float | None], float]] = {}

    def get(self, session: Session, bridge_id: int) -> tuple[str, ...]:
        codes = self._codes.get(bridge_id)
        if codes is None:
            codes = tuple(registered_codes(session, bridge_id))
            if len(self._codes) >= self.max_bridges:
                self._codes.clear()
                self._f1.clear()
            self._codes[bridge_id] = codes
        return codes

    def cached(self, bridge_id: int) -> tuple[tuple[str, ...], float | None, float | None] | None:
        """(codes, f1_hz, prefilter_cutoff_hz) when all are held and the f1 is fresh; else None
        (`get` and `analysis_settings` then read them)."""
        codes = self._codes.get(bridge_id)
        settings = self._fresh_settings(bridge_id, time.monotonic())
        return None if codes is None or settings is None else (codes, *settings)

    def f1_hz(self, session: Session, bridge_id: int) -> float | None:
        return self.analysis_settings(session, bridge_id)[0]

    def analysis_settings(self, session: Session, bridge_id: int) -> tuple[float | None, float | None]:
        """(f1_hz, prefilter_cutoff_hz) of the bridge, re-read after `f1_ttl_s`."""
        now = time.monotonic()
        settings = self._fresh_settings(bridge_id, now)
        if settings is None:
            settings = bridge_analysis_settings(session, bridge_id)
            self._f1[bridge_id] = (settings, now)
        return settings

    def _fresh_settings(self, bridge_id: int, now: float) -> tuple[float | None, float | None] | None:
        cached = self._f1.get(bridge_id)
        return None if cached is None or now - cached[1] > self.f1_ttl_s else cached[0]

    def forget(self, bridge_id: int) -> None:
        self._codes.pop(bridge_id, None)
        self._f1.pop(bridge_id, None)


def _codes_for(
    session: Session, bridge_id: int, cache: SensorCodeCache | None
) -> tuple[Sequence[str], float | None, float | None]:
    """Sensor codes, f1_hz and pre-filter cut-off of the bridge."""
    if cache is None:
        return (registered_codes(session, bridge_id), *bridge_analysis_settings(session, bridge_id))
    return (cache.get(session, bridge_id), *cache.analysis_settings(session, bridge_id))


def ingest_passage(
    session: Session,
    bridge_id: int,
    body: PassageInput,
    settings: Settings,
    cache: SensorCodeCache | None = None,
) -> IngestOutcome:
    """One passage: `NotFound`, `InvalidInput`, `Conflict`, else stored or replayed."""
    codes, f1_hz, cutoff_hz = _codes_for(session, bridge_id, cache)
    now = utc_now()
    prepared = prepare_passage(body, codes, settings.max_samples_per_trace, now, f1_hz, cutoff_hz)
    try:
        return store_passage(session, bridge_id, prepared, now)
    except BridgeGone:
        if cache is not None:
            cache.forget(bridge_id)
        raise


def ingest_new_passage(
    engine: Engine, bridge_id: int, body: PassageInput, settings: Settings, cache: SensorCodeCache
) -> IngestOutcome | None:
    """`ingest_passage` for its common case, without a session: a bridge whose sensors and
    analysis settings are cached, and a vendor id not stored yet, on PostgreSQL.

    The passage is checked as `ingest_passage` checks it (`InvalidInput`) and stored in one
    autocommit statement, committed when this returns. None, with nothing stored, when the
    general path must answer: another database, a bridge not cached (or its f1 due for a
    re-read), or a vendor id already stored (a retry or a conflict, which take reads).
    """
    if not can_insert_without_session(engine):
        return None
    new = _new_passage(bridge_id, body, settings, cache)
    if new is None:
        return None
    values, prepared = new
    with _bridge_gone_on_foreign_key(bridge_id, cache):
        new_id = repo.insert_new_passage_autocommit(
            engine, values, prepared.sensor_codes, prepared.traces_f32
        )
    return _created(new_id, values)


async def ingest_new_passage_async(
    writer: AsyncPassageWriter,
    bridge_id: int,
    body: PassageInput,
    settings: Settings,
    cache: SensorCodeCache,
) -> IngestOutcome | None:
    """`ingest_new_passage` with the insert awaited on the event loop (`AsyncPassageWriter`):
    the checks and the encoding run on the loop, and it serves other requests during the round
    trip. None, with nothing stored, for the same cases."""
    new = _new_passage(bridge_id, body, settings, cache)
    if new is None:
        return None
    values, prepared = new
    with _bridge_gone_on_foreign_key(bridge_id, cache):
        new_id = await writer.insert_new_passage(values, prepared.sensor_codes, prepared.traces_f32)
    return _created(new_id, values)


@contextmanager
def _bridge_gone_on_foreign_key(bridge_id: int, cache: SensorCodeCache) -> Iterator[None]:
    # The vendor id cannot collide (ON CONFLICT DO NOTHING): only the bridge's foreign key.
    try:
        yield
    except IntegrityError as exc:
        cache.forget(bridge_id)
        raise BridgeGone(f"No bridge with id {bridge_id}.") from exc


def _created(new_id: int | None, values: dict[str, Any]) -> IngestOutcome | None:
    return None if new_id is None else IngestOutcome(passage=Passage(id=new_id, **values), created=True)


def _new_passage(
    bridge_id: int, body: PassageInput, settings: Settings, cache: SensorCodeCache
) -> tuple[dict[str, Any], PreparedPassage] | None:
    """The row values and the prepared passage, checked against the cached bridge; None when
    the bridge is not cached (the general path reads it)."""
    known = cache.cached(bridge_id)
    if known is None:
        return None
    codes, f1_hz, cutoff_hz = known
    now = utc_now()
    prepared = prepare_passage(body, codes, settings.max_samples_per_trace, now, f1_hz, cutoff_hz)
    return _passage_values(bridge_id, prepared, now), prepared


def check_batch_size(n_items: int, max_batch_items: int) -> None:
    if not 1 <= n_items <= max_batch_items:
        raise InvalidInput(
            f"A batch holds 1 to {max_batch_items} passages, got {n_items}.",
            errors=[field_error(["body", "passages"], f"1 to {max_batch_items} items", "batch_size")],
            max_batch_items=max_batch_items,
        )


def ingest_batch(
    session: Session,
    bridge_id: int,
    items: Sequence[PassageInput | ProblemError],
    settings: Settings,
    cache: SensorCodeCache | None = None,
) -> list[IngestOutcome | ProblemError]:
    """Each item on its own (its own savepoint): one bad item never blocks the others.

    `items` holds each validated passage, or the error its validation raised (kept in place
    so that every result keeps its item's index); the result for each is its outcome or
    its error.
    """
    codes, f1_hz, cutoff_hz = _codes_for(session, bridge_id, cache)
    check_batch_size(len(items), settings.max_batch_items)
    now = utc_now()
    results: list[IngestOutcome | ProblemError] = []
    for item in items:
        if isinstance(item, ProblemError):
            results.append(item)
            continue
        try:
            prepared = prepare_passage(item, codes, settings.max_samples_per_trace, now, f1_hz, cutoff_hz)
            with session.begin_nested():
                results.append(store_passage(session, bridge_id, prepared, now))
        except ProblemError as exc:
            if isinstance(exc, BridgeGone) and cache is not None:
                cache.forget(bridge_id)
            results.append(exc)
    return results
