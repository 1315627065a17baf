"""Database factories for worker and service tests: rows as the ingestion API stores them.

They write the tables directly, so worker tests do not depend on the HTTP layer;
the API's own tests check that ingestion stores exactly this shape.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

import numpy as np
from sqlalchemy import insert
from sqlalchemy.orm import Session

from app.db.models import Baseline, BaselineBin, Bridge, Passage, PassageTrace, Sensor
from app.db.repositories import passages as passages_repo
from tests import synthetic

T0 = datetime(2026, 12, 1, tzinfo=UTC)


def make_bridge(session: Session, name: str = "Synthetic bridge", **overrides: object) -> Bridge:
    body = synthetic.bridge_body(name)
    fields = {
        "span_m": body["span_m"],
        "width_m": body["width_m"],
        "f1_hz": body["f1_hz"],
        "window_s": body["window_s"],
        "velocity_bin_m_s": body["velocity_bin_m_s"],
        "min_passages_per_bin": 1,
        "min_dynamic_increment": 0.01,
    }
    fields.update(overrides)
    now = datetime.now(UTC)
    fields.setdefault("f1_since", None if fields["f1_hz"] is None else now)
    if fields["f1_hz"] is None:
        fields.setdefault("f1_source", "estimating")
    bridge = Bridge(name=name, created_at=now, **fields)
    bridge.sensors = [
        Sensor(code=s["code"], position=i, x_m=s["x_m"], y_m=s["y_m"], sensor_group=s["group"])
        for i, s in enumerate(body["sensors"])
    ]
    session.add(bridge)
    session.flush()
    return bridge


def build_active_baseline(
    session: Session, bridge: Bridge, start: datetime, end: datetime, name: str = "healthy"
) -> Baseline:
    """The service's baseline of the bridge's processed passages in [start, end) (its vehicle
    class, two-truck passages left out), built and activated as the API's POST does."""
    from app.services.baselines import create_baseline

    baseline, _ = create_baseline(
        session,
        bridge,
        name=name,
        start=start,
        end=end,
        vehicle_class=None,
        activate=True,
        include_multiple_presence=False,
        now=datetime.now(UTC),
    )
    return baseline


def add_active_baseline(
    session: Session,
    bridge: Bridge,
    period_start: datetime,
    mean_daf_of_bin: Callable[[int], float],
    *,
    n_bins: int,
    first_bin: int = 40,
    count: int = 20,
    std_daf: float = 0.02,
    n_passages: int = 3000,
) -> Baseline:
    """A 30-day '1+1+3' baseline with bins ``first_bin ..`` for every sensor, made the active one.

    The bins are written directly (``mean_daf_of_bin(i)`` for the i-th), without the passages
    that would have built them: for tests and benches of what reads a baseline.
    """
    baseline = Baseline(
        bridge_id=bridge.id,
        name="healthy",
        period_start=period_start,
        period_end=period_start + timedelta(days=30),
        vehicle_class="1+1+3",
        n_passages=n_passages,
        created_at=datetime.now(UTC),
    )
    session.add(baseline)
    session.flush()
    session.execute(
        insert(BaselineBin),
        [
            {
                "baseline_id": baseline.id,
                "sensor_id": s.id,
                "velocity_bin": first_bin + b,
                "count": count,
                "mean_daf": mean_daf_of_bin(b),
                "std_daf": std_daf,
            }
            for s in bridge.sensors
            for b in range(n_bins)
        ],
    )
    bridge.active_baseline_id = baseline.id
    return baseline


def make_passage(
    session: Session,
    bridge: Bridge,
    vendor_id: str,
    measured_at: datetime,
    speed_m_s: float,
    *,
    multiple_presence: bool = False,
    passage_id: int | None = None,
    trace_encoding: str | None = None,
    **synthetic_options: object,
) -> Passage:
    """A queued passage and its trace row (in ``trace_encoding``, default as ingestion writes)."""
    record = synthetic.synthetic_passage(speed_m_s, **synthetic_options)  # type: ignore[arg-type]
    return add_queued_passage(
        session,
        bridge.id,
        vendor_id,
        record.total_microstrain,
        list(record.sensor_codes),
        measured_at=measured_at,
        speed_m_s=speed_m_s,
        axle_weights_kn=list(record.axle_weights_kn),
        axle_spacings_m=list(record.axle_spacings_m),
        sampling_rate_hz=record.sampling_rate_hz,
        multiple_presence=multiple_presence,
        passage_id=passage_id,
        trace_encoding=trace_encoding,
    )


def add_queued_passage(
    session: Session,
    bridge_id: int,
    vendor_id: str,
    strain_microstrain: np.ndarray,
    sensor_codes: list[str],
    *,
    measured_at: datetime,
    speed_m_s: float,
    axle_weights_kn: list[float],
    axle_spacings_m: list[float],
    sampling_rate_hz: float,
    temperature_c: float | None = None,
    multiple_presence: bool = False,
    passage_id: int | None = None,
    trace_encoding: str | None = None,
) -> Passage:
    """A queued passage row and its trace row for `strain_microstrain` (rows in `sensor_codes`
    order, stored as float32 in ``trace_encoding``, default as ingestion writes)."""
    strain = np.asarray(strain_microstrain).astype("<f4")
    passage = Passage(
        id=passage_id,
        bridge_id=bridge_id,
        vendor_passage_id=vendor_id,
        body_sha256=hashlib.sha256(strain.tobytes()).hexdigest(),
        measured_at=measured_at,
        received_at=datetime.now(UTC),
        speed_m_s=speed_m_s,
        axle_weights_kn=axle_weights_kn,
        axle_spacings_m=axle_spacings_m,
        sampling_rate_hz=sampling_rate_hz,
        n_samples=strain.shape[1],
        missing_sensors=[],
        temperature_c=temperature_c,
        multiple_presence=multiple_presence,
        status="queued",
        attempts=0,
    )
    session.add(passage)
    session.flush()
    session.add(
        PassageTrace(
            passage_id=passage.id,
            sensor_codes=sensor_codes,
            **passages_repo.trace_columns(strain, trace_encoding),
        )
    )
    return passage


def speeds_m_s(n: int, seed: int, low: float = 15.0, high: float = 18.0) -> np.ndarray:
    """Speeds drawn so that each 0.3 m/s bin gets several passages."""
    return np.random.default_rng(seed).uniform(low, high, size=n)


def fleet(
    session: Session,
    bridge: Bridge,
    n: int,
    start: datetime,
    spacing: timedelta,
    *,
    prefix: str,
    seed: int,
    damage: float = 0.0,
    trace_encoding: str | None = None,
) -> list[Passage]:
    return [
        make_passage(
            session,
            bridge,
            f"{prefix}-{i}",
            start + i * spacing,
            float(v),
            damage=damage,
            dynamic_phase_rad=0.3 * (i % 7),
            trace_encoding=trace_encoding,
        )
        for i, v in enumerate(speeds_m_s(n, seed))
    ]
