"""Analysis of claimed passages: pure numpy, no database, no locks held.

A batch is claimed and loaded in one statement (`app.db.repositories.queue.claim_and_load`),
analysed here, then written in a single transaction by
`app.services.processing.record_batch`. Either all of a batch's writes land or none
do, so a worker killed at any point leaves its passages claimable again (after the
lease) and never counts one twice.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np

from app.analysis.f1 import REASON_FIT_FAILED, F1Estimate, estimate_f1, tail_start_index
from app.analysis.passage import analyse_passage
from app.db.models import PassageTrace
from app.db.repositories.queue import ClaimedPassage, ClaimedTrace
from app.services.damage_index import SensorLayout
from app.services.processing import AnalysedPassage, Failure, HeldPassage, Result
from app.services.windows import window_bounds

logger = logging.getLogger(__name__)


def decode_trace(trace: PassageTrace | ClaimedTrace, n_samples: int) -> np.ndarray:
    """Raw traces back to (n_sensors, n_samples) in ``trace.sensor_codes`` order, microstrain.

    In the row's own encoding: float32 for legacy rows, float64 within half the row's
    quantisation step for compressed ones; a corrupt row raises a ValueError.
    """
    from app.db.repositories.passages import decode_trace_row

    return decode_trace_row(trace, n_samples)


def passage_f1(strain: np.ndarray, passage: ClaimedPassage) -> F1Estimate:
    """The passage's f1 from its free-vibration tail, in the default search band.

    The tail starts where the vendor's layout puts the last axle's exit (sample 0 is the
    first axle on the entry support; `app.analysis.f1.tail_start_index` from span, axle
    spacings and speed). The band is not narrowed around the registered f1: the estimate
    must be able to disagree with it. A record the estimator refuses (a non-finite sample
    in the tail) gets no f1 with a reason; it never fails the passage's DAF analysis.
    """
    start = tail_start_index(
        passage.sampling_rate_hz, passage.speed_m_s, passage.axle_spacings_m, passage.span_m
    )
    try:
        return estimate_f1(strain, passage.sampling_rate_hz, start)
    except ValueError as exc:
        return F1Estimate(None, None, None, None, None, None, 0, f"{REASON_FIT_FAILED}: {exc}")


#: Longest `daf_reason` stored (the column's size).
MAX_DAF_REASON_CHARS = 500
#: Sensor codes named per reason before "and N more".
MAX_CODES_NAMED = 12


def missing_daf_reason(codes: Sequence[str], reasons: Sequence[str | None]) -> str | None:
    """One sentence on the passage's sensors without a DAF, by reason; None when all have one.

    E.g. "no DAF at 15 of 15 sensors: A1, A2, ... (no tension peak: ...)": what a vendor reads
    to find a reversed sign or a dead gauge, and an engineer to see why a passage counts for
    nothing in the DI.
    """
    by_reason: dict[str, list[str]] = {}
    for code, reason in zip(codes, reasons, strict=True):
        if reason is not None:
            by_reason.setdefault(reason, []).append(code)
    if not by_reason:
        return None
    n_missing = sum(map(len, by_reason.values()))
    parts = []
    for reason, named in by_reason.items():
        shown = ", ".join(named[:MAX_CODES_NAMED])
        more = f" and {len(named) - MAX_CODES_NAMED} more" if len(named) > MAX_CODES_NAMED else ""
        parts.append(f"{shown}{more} ({reason})")
    text = f"no DAF at {n_missing} of {len(codes)} sensors: " + "; ".join(parts)
    return text[:MAX_DAF_REASON_CHARS]


def _f1_fields(f1: F1Estimate) -> dict[str, float | str | None]:
    return {
        "f1_hz": f1.f1_hz,
        "f1_standard_error_hz": f1.standard_error_hz,
        "f1_quality_db": f1.snr_db if f1.snr_db is None or np.isfinite(f1.snr_db) else None,
        "f1_reason": None if f1.reason is None else f1.reason[:300],
    }


def analyse_one(passage: ClaimedPassage, layout: SensorLayout, include_multiple_presence: bool) -> Result:
    if passage.trace is None:
        raise ValueError("raw traces are missing")
    strain = decode_trace(passage.trace, passage.n_samples)
    # f1 from the raw record: its tail fit has its own band, and it must not move with the
    # DAF's pre-filter (the cut-off is applied inside analyse_passage, before the peak).
    f1 = passage_f1(strain, passage)
    if passage.f1_hz is None:
        # The bridge estimates its f1: no DAF without it (it sets the MAF span), and none
        # with a guess; the passage is processed in full once the estimate is stable.
        return HeldPassage(passage.passage_id, passage.bridge_id, **_f1_fields(f1))  # type: ignore[arg-type]
    result = analyse_passage(
        strain,
        sampling_rate_hz=passage.sampling_rate_hz,
        f1_hz=passage.f1_hz,
        speed_m_s=passage.speed_m_s,
        velocity_bin_width_m_s=passage.velocity_bin_m_s,
        axle_spacings_m=passage.axle_spacings_m,
        prefilter_cutoff_hz=passage.prefilter_cutoff_hz,
    )
    id_of = layout.id_of_code
    sensor_ids = np.array([id_of[code] for code in passage.trace.sensor_codes], dtype=np.int64)
    dafs = np.asarray(result.daf, dtype=np.float64)
    start, end = window_bounds(passage.measured_at, passage.window_s)
    return AnalysedPassage(
        passage_id=passage.passage_id,
        bridge_id=passage.bridge_id,
        window_start=start,
        window_end=end,
        velocity_bin=result.velocity_bin,
        vehicle_class=result.vehicle_class,
        filter_span_samples=result.filter_span_samples,
        sensor_ids=sensor_ids,
        dafs=np.where(np.isfinite(dafs), dafs, np.nan),
        counts_in_windows=include_multiple_presence or not passage.multiple_presence,
        temperature_c=passage.temperature_c,
        daf_reason=missing_daf_reason(passage.trace.sensor_codes, result.no_daf_reasons),
        **_f1_fields(f1),  # type: ignore[arg-type]
    )


def analyse_claimed(
    claimed: Sequence[ClaimedPassage],
    layouts: Mapping[int, SensorLayout],
    include_multiple_presence: bool,
) -> tuple[list[Result], list[Failure]]:
    """Analyse claimed passages; failures are kept, not raised."""
    analysed: list[Result] = []
    failures: list[Failure] = []
    for passage in claimed:
        try:
            analysed.append(analyse_one(passage, layouts[passage.bridge_id], include_multiple_presence))
        except Exception as exc:  # a bad passage is recorded and retried, never blocks the queue
            logger.warning(
                "passage analysis failed", extra={"passage_id": passage.passage_id, "error": str(exc)}
            )
            failures.append(Failure(passage.passage_id, f"{type(exc).__name__}: {exc}"))
    return analysed, failures
