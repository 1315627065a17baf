"""Tables. Schemas for the API live in app/api; these classes are storage only.

Raw data (passages and their traces) is the system of record. Everything else here
(DAF rows, window accumulators, window DI, baseline bins) is derived and can be
rebuilt from the raw data by ``shm reprocess``.
"""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db import trace_codec
from app.db.base import Base, BigIntPK, UTCDateTime


class PassageStatus(StrEnum):
    """Where a passage is in the work queue; the one list of them (the CHECK below uses it)."""

    QUEUED = "queued"
    PROCESSING = "processing"
    PROCESSED = "processed"
    REJECTED = "rejected"
    # Its f1 is measured, its DAF waits for the bridge's own f1 estimate to be stable (a bridge
    # registered without f1_hz); re-queued, and then processed in full, once it is.
    AWAITING_F1 = "awaiting_f1"


PASSAGE_STATUSES = tuple(PassageStatus)
#: In the worker's hands (queued or claimed): what `shm reprocess` waits for.
UNFINISHED_STATUSES = (PassageStatus.QUEUED, PassageStatus.PROCESSING)
#: Without a DAF yet, but going to get one: what a baseline over their period must wait for.
DAF_PENDING_STATUSES = (*UNFINISHED_STATUSES, PassageStatus.AWAITING_F1)


class F1Source(StrEnum):
    """Where the f1 that sets a bridge's MAF span comes from."""

    REGISTERED = "registered"  # sent with the registration (or set by `shm reprocess --f1-hz`)
    ESTIMATED = "estimated"  # measured from the bridge's first passages' free-vibration tails
    ESTIMATING = "estimating"  # registered without f1_hz, estimate not yet stable: no f1 in use


F1_SOURCE_CHECK = (
    f"(f1_source = '{F1Source.ESTIMATING}' AND f1_hz IS NULL AND f1_since IS NULL)"
    f" OR (f1_source IN ('{F1Source.REGISTERED}', '{F1Source.ESTIMATED}')"
    " AND f1_hz IS NOT NULL AND f1_since IS NOT NULL)"
)


class Bridge(Base):
    __tablename__ = "bridges"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    span_m: Mapped[float] = mapped_column(Float)
    width_m: Mapped[float] = mapped_column(Float)
    # The f1 the MAF span uses (null while it is being estimated, see `f1_source`).
    f1_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    f1_source: Mapped[str] = mapped_column(
        String(16), default=F1Source.REGISTERED, server_default=F1Source.REGISTERED.value
    )
    f1_since: Mapped[datetime | None] = mapped_column(
        UTCDateTime, nullable=True, doc="When the f1 in use was set; null while estimating."
    )
    # The estimate that was fixed (f1_source 'estimated'): its standard error and passages.
    f1_estimate_standard_error_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    f1_estimate_count: Mapped[int | None] = mapped_column(Integer, nullable=True)
    window_s: Mapped[int] = mapped_column(Integer)
    velocity_bin_m_s: Mapped[float] = mapped_column(Float)
    min_passages_per_bin: Mapped[int] = mapped_column(Integer)
    min_dynamic_increment: Mapped[float] = mapped_column(Float)
    active_baseline_id: Mapped[int | None] = mapped_column(
        ForeignKey("baselines.id", use_alter=True, ondelete="SET NULL"), nullable=True
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    prefilter_cutoff_hz: Mapped[float | None] = mapped_column(
        Float, nullable=True, doc="Zero-phase low-pass before the peak, Hz; NULL: none (the paper)."
    )
    prefilter_changed_at: Mapped[datetime | None] = mapped_column(
        UTCDateTime,
        nullable=True,
        doc="Set when the cut-off changed while passages existed: DAFs mix cut-offs until a reprocess.",
    )
    temperature_bin_width_c: Mapped[float | None] = mapped_column(
        Float,
        nullable=True,
        doc="Width of the damage score's temperature bins, degC; NULL: velocity cells only.",
    )

    sensors: Mapped[list[Sensor]] = relationship(
        back_populates="bridge", order_by="Sensor.position", lazy="selectin"
    )

    __table_args__ = (
        CheckConstraint("span_m > 0 AND width_m > 0 AND f1_hz > 0", name="positive_geometry"),
        CheckConstraint("window_s > 0 AND velocity_bin_m_s > 0", name="positive_binning"),
        CheckConstraint(
            "prefilter_cutoff_hz IS NULL OR prefilter_cutoff_hz > 0", name="positive_prefilter_cutoff"
        ),
        CheckConstraint(
            "temperature_bin_width_c IS NULL OR temperature_bin_width_c > 0",
            name="positive_temperature_bin_width",
        ),
        # An f1 and its date exactly when one is in use (IS NULL spelt out: NULL passes a CHECK).
        CheckConstraint(F1_SOURCE_CHECK, name="f1_source_consistent"),
    )


class Sensor(Base):
    __tablename__ = "sensors"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"))
    code: Mapped[str] = mapped_column(String(64))
    position: Mapped[int] = mapped_column(Integer, doc="Order in which the bridge lists it.")
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    sensor_group: Mapped[str] = mapped_column(String(64))

    bridge: Mapped[Bridge] = relationship(back_populates="sensors")

    __table_args__ = (UniqueConstraint("bridge_id", "code"),)


class Passage(Base):
    """One truck passage as the vendor sent it, plus its processing state."""

    __tablename__ = "passages"

    id: Mapped[int] = mapped_column(BigIntPK, primary_key=True, autoincrement=True)
    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"))
    vendor_passage_id: Mapped[str] = mapped_column(String(200))
    body_sha256: Mapped[str] = mapped_column(
        String(64), doc="Digest of the canonical body: tells a retry from a conflict."
    )
    measured_at: Mapped[datetime] = mapped_column(UTCDateTime)
    received_at: Mapped[datetime] = mapped_column(UTCDateTime)
    speed_m_s: Mapped[float] = mapped_column(Float)
    axle_weights_kn: Mapped[list[float]] = mapped_column(JSON)
    axle_spacings_m: Mapped[list[float]] = mapped_column(JSON)
    sampling_rate_hz: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    missing_sensors: Mapped[list[str]] = mapped_column(JSON)
    temperature_c: Mapped[float | None] = mapped_column(Float, nullable=True)
    lane: Mapped[int | None] = mapped_column(Integer, nullable=True)
    multiple_presence: Mapped[bool] = mapped_column(Boolean, default=False)

    status: Mapped[str] = mapped_column(String(16), default=PassageStatus.QUEUED)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    claim_token: Mapped[str | None] = mapped_column(String(36), nullable=True)
    lease_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    claim_batch_size: Mapped[int | None] = mapped_column(
        Integer, nullable=True, doc="Passages claimed together with this one, last time (for bisection)."
    )
    last_error: Mapped[str | None] = mapped_column(Text, nullable=True)
    processed_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)

    # Results of processing (null until processed).
    velocity_bin: Mapped[int | None] = mapped_column(Integer, nullable=True)
    vehicle_class: Mapped[str | None] = mapped_column(String(64), nullable=True)
    window_start: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    filter_span_samples: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # First natural frequency from the free-vibration tail (app.analysis.f1.estimate_f1):
    # null with a reason when the tail is too short or too noisy.
    f1_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    f1_standard_error_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    f1_quality_db: Mapped[float | None] = mapped_column(
        Float, nullable=True, doc="Output SNR of the tail's fit, dB; null when no fit was made."
    )
    f1_reason: Mapped[str | None] = mapped_column(
        String(300), nullable=True, doc="Why there is no f1 (null when there is one or before processing)."
    )
    daf_reason: Mapped[str | None] = mapped_column(
        String(500),
        nullable=True,
        doc="Which sensors have no DAF and why (null when every sensor has one or before processing).",
    )

    __table_args__ = (
        UniqueConstraint("bridge_id", "vendor_passage_id"),
        CheckConstraint(
            "status IN ({})".format(", ".join(f"'{s}'" for s in PassageStatus)), name="known_status"
        ),
        CheckConstraint("attempts >= 0", name="attempts_non_negative"),
        Index("ix_passages_bridge_measured", "bridge_id", "measured_at"),
        # The claim query scans only unfinished passages.
        Index("ix_passages_status_id", "status", "id"),
    )


class PassageTrace(Base):
    """Raw strain (n_sensors, n_samples), microstrain, rows in ``sensor_codes`` order.

    ``strain_encoded`` holds the traces in the named ``encoding`` (``app.db.trace_codec``):
    ``"f32le"`` (legacy, raw float32) or ``"q-delta-zstd-v1"`` (quantised at
    ``step_microstrain``, delta-coded, zstd). Read them with ``trace_codec.decode_traces``.
    """

    __tablename__ = "passage_traces"
    __table_args__ = (
        # Every row names an encoding its readers know, with a step exactly where it has one
        # (IS NOT NULL spelt out: a CHECK that evaluates to NULL passes).
        CheckConstraint(
            f"(encoding = '{trace_codec.F32LE}' AND step_microstrain IS NULL)"
            f" OR (encoding = '{trace_codec.Q_DELTA_ZSTD_V1}' AND step_microstrain IS NOT NULL AND step_microstrain > 0)",
            name="known_encoding",
        ),
    )

    passage_id: Mapped[int] = mapped_column(
        BigInteger().with_variant(Integer(), "sqlite"),
        ForeignKey("passages.id", ondelete="CASCADE"),
        primary_key=True,
    )
    sensor_codes: Mapped[list[str]] = mapped_column(JSON)
    encoding: Mapped[str] = mapped_column(String(32))
    step_microstrain: Mapped[float | None] = mapped_column(Float, nullable=True)
    # STORAGE EXTERNAL on PostgreSQL (migration 0016): already compressed, never pglz'd again.
    strain_encoded: Mapped[bytes] = mapped_column(LargeBinary)


class PassageDaf(Base):
    __tablename__ = "passage_dafs"

    passage_id: Mapped[int] = mapped_column(
        BigInteger().with_variant(Integer(), "sqlite"),
        ForeignKey("passages.id", ondelete="CASCADE"),
        primary_key=True,
    )
    # No foreign key to sensors (migration 0015): a check per inserted row cost the worker a tenth of
    # its CPU; the passage's key cascades, and sensors are only ever deleted with their bridge.
    sensor_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    daf: Mapped[float | None] = mapped_column(Float, nullable=True, doc="Null: no static response.")


class DamageWindow(Base):
    """One DI time window of a bridge; its row is the lock that serialises its updates."""

    __tablename__ = "damage_windows"

    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"), primary_key=True)
    window_start: Mapped[datetime] = mapped_column(UTCDateTime, primary_key=True)
    window_end: Mapped[datetime] = mapped_column(UTCDateTime)
    n_passages: Mapped[int] = mapped_column(Integer, default=0)
    baseline_id: Mapped[int | None] = mapped_column(
        ForeignKey("baselines.id", ondelete="SET NULL"), nullable=True
    )
    di_percent: Mapped[float | None] = mapped_column(Float, nullable=True)
    di_by_group_percent: Mapped[dict[str, float | None]] = mapped_column(JSON, default=dict)
    n_bins: Mapped[int] = mapped_column(Integer, default=0)
    n_cells: Mapped[int] = mapped_column(Integer, default=0)
    coverage: Mapped[float | None] = mapped_column(Float, nullable=True)
    # The calibrated damage score (app.analysis.damage_score): N(0, 1) on a healthy bridge.
    damage_score: Mapped[float | None] = mapped_column(Float, nullable=True)
    damage_score_p_value: Mapped[float | None] = mapped_column(Float, nullable=True)
    damage_score_by_group: Mapped[dict[str, float | None] | None] = mapped_column(JSON, nullable=True)
    damage_score_n_cells: Mapped[int | None] = mapped_column(Integer, nullable=True)
    di_noise_floor_percent: Mapped[float | None] = mapped_column(
        Float, nullable=True, doc="The DI a healthy bridge shows with this window's cell counts."
    )
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime)
    # f1 and temperature sums of the passages counted in the window (app.analysis.f1_window):
    # the window's f1, its standard error and mean temperature are derived from them when read.
    f1_count: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    f1_sum_weight_per_hz2: Mapped[float] = mapped_column(
        Float, default=0.0, server_default="0", doc="Sum of 1 / se^2, 1/Hz^2."
    )
    f1_sum_weighted_per_hz: Mapped[float] = mapped_column(
        Float, default=0.0, server_default="0", doc="Sum of f1 / se^2, 1/Hz."
    )
    f1_sum_weighted_sq: Mapped[float] = mapped_column(
        Float, default=0.0, server_default="0", doc="Sum of f1^2 / se^2, dimensionless."
    )
    temperature_count: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    temperature_sum_c: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")


class WindowAccumulator(Base):
    """Running count, sum and sum of squares of DAF for one window cell."""

    __tablename__ = "window_accumulators"

    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"), primary_key=True)
    window_start: Mapped[datetime] = mapped_column(UTCDateTime, primary_key=True)
    vehicle_class: Mapped[str] = mapped_column(String(64), primary_key=True)
    # No foreign key to sensors, as for passage_dafs (migration 0015); the bridge's key cascades.
    sensor_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    velocity_bin: Mapped[int] = mapped_column(Integer, primary_key=True)
    count: Mapped[int] = mapped_column(Integer)
    sum_daf: Mapped[float] = mapped_column(Float)
    sum_sq_daf: Mapped[float] = mapped_column(Float)


class Baseline(Base):
    __tablename__ = "baselines"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(200))
    period_start: Mapped[datetime] = mapped_column(UTCDateTime)
    period_end: Mapped[datetime] = mapped_column(UTCDateTime)
    vehicle_class: Mapped[str] = mapped_column(String(64))
    n_passages: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    # The damage score's healthy moments, measured on the members (`calibrate_score`);
    # null on baselines built before the score existed (their windows use the uncalibrated model).
    score_mean_z2: Mapped[float | None] = mapped_column(Float, nullable=True)
    score_dispersion: Mapped[float | None] = mapped_column(Float, nullable=True)
    score_n_pseudo_windows: Mapped[int | None] = mapped_column(Integer, nullable=True)
    score_passages_per_window: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # k3[Q] / (8 k); null on baselines calibrated before it was measured (two-cumulant reading).
    score_third_cumulant: Mapped[float | None] = mapped_column(Float, nullable=True)
    # Q is divided by it before its tail is read; null on baselines calibrated before (1).
    score_tail_guard: Mapped[float | None] = mapped_column(Float, nullable=True)
    # The temperature bin width the calibration's cells were split by (each cell's own sd);
    # null: velocity cells and the sensors' pooled sd.
    score_temperature_bin_width_c: Mapped[float | None] = mapped_column(Float, nullable=True)
    false_alarms_per_year: Mapped[float] = mapped_column(Float, default=1.0, server_default="1.0")

    bins: Mapped[list[BaselineBin]] = relationship(
        order_by="(BaselineBin.sensor_id, BaselineBin.velocity_bin)", lazy="raise"
    )

    __table_args__ = (UniqueConstraint("bridge_id", "name"),)


class BaselineMember(Base):
    """A passage a baseline was built from: a rebuild takes the same set, not late arrivals."""

    __tablename__ = "baseline_members"

    baseline_id: Mapped[int] = mapped_column(ForeignKey("baselines.id", ondelete="CASCADE"), primary_key=True)
    passage_id: Mapped[int] = mapped_column(
        BigInteger().with_variant(Integer(), "sqlite"),
        ForeignKey("passages.id", ondelete="CASCADE"),
        primary_key=True,
    )


class BaselineBin(Base):
    __tablename__ = "baseline_bins"

    baseline_id: Mapped[int] = mapped_column(ForeignKey("baselines.id", ondelete="CASCADE"), primary_key=True)
    sensor_id: Mapped[int] = mapped_column(ForeignKey("sensors.id", ondelete="CASCADE"), primary_key=True)
    velocity_bin: Mapped[int] = mapped_column(Integer, primary_key=True)
    count: Mapped[int] = mapped_column(Integer)
    mean_daf: Mapped[float] = mapped_column(Float)
    std_daf: Mapped[float] = mapped_column(Float)


class ApiKey(Base):
    """A caller's identity: a role, the bridges it may touch, and only the hash of its secret."""

    __tablename__ = "api_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    prefix: Mapped[str] = mapped_column(
        String(32), unique=True, doc="Public part of the key, shown in lists."
    )
    key_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(200))
    role: Mapped[str] = mapped_column(String(16))
    bridge_ids: Mapped[list[int] | None] = mapped_column(
        JSON, nullable=True, doc="Bridges in scope; null means every bridge (admin keys only)."
    )
    can_manage_baselines: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    last_used_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)

    __table_args__ = (CheckConstraint("role IN ('admin', 'operator', 'vendor')", name="known_role"),)


class AuditEvent(Base):
    """One write action: who (the key), what (method and path, the answer), when."""

    __tablename__ = "audit_events"

    id: Mapped[int] = mapped_column(BigIntPK, primary_key=True)
    api_key_id: Mapped[int | None] = mapped_column(
        ForeignKey("api_keys.id", ondelete="SET NULL"), nullable=True
    )
    key_prefix: Mapped[str | None] = mapped_column(String(32), nullable=True)
    action: Mapped[str] = mapped_column(String(16), doc="HTTP method or CLI verb.")
    target: Mapped[str] = mapped_column(String(500), doc="Path of the resource acted on.")
    status: Mapped[int] = mapped_column(Integer)
    at: Mapped[datetime] = mapped_column(UTCDateTime)

    __table_args__ = (Index("ix_audit_events_at", "at"),)


# --- Alerting (issue 9): rules, their events, webhook endpoints, the outbox, attempts. ---

ALERT_STATES = ("normal", "pending", "firing", "resolved", "no_data", "error")
ALERT_INDICATORS = ("damage_score", "di_percent", "group_di_percent")
DELIVERY_STATUSES = ("pending", "delivered", "failed", "abandoned")
ENDPOINT_STATUSES = ("active", "failing", "disabled")


class AlertRule(Base):
    """One indicator of a bridge's windows, watched; its current state lives on the row.

    The row is also the lock that serialises evaluations of the rule (two workers
    finishing windows of one bridge evaluate one after the other).
    """

    __tablename__ = "alert_rules"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(200))
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    indicator: Mapped[str] = mapped_column(String(32))
    sensor_group: Mapped[str | None] = mapped_column(String(64), nullable=True)
    threshold_auto: Mapped[bool] = mapped_column(Boolean, default=False)
    false_alarm_rate: Mapped[float | None] = mapped_column(Float, nullable=True)
    trigger_threshold: Mapped[float | None] = mapped_column(Float, nullable=True)
    clear_threshold: Mapped[float | None] = mapped_column(Float, nullable=True)
    for_windows: Mapped[int] = mapped_column(Integer, default=1)
    min_coverage: Mapped[float] = mapped_column(Float, default=0.0)
    min_passages: Mapped[int] = mapped_column(Integer, default=1)
    no_data_after_s: Mapped[int] = mapped_column(Integer)
    max_rejected_share: Mapped[float] = mapped_column(Float)
    rejected_lookback_s: Mapped[int] = mapped_column(Integer)
    endpoint_ids: Mapped[list[int]] = mapped_column(JSON, default=list)

    state: Mapped[str] = mapped_column(String(16), default="normal")
    state_since: Mapped[datetime] = mapped_column(UTCDateTime)
    last_value: Mapped[float | None] = mapped_column(Float, nullable=True)
    last_window_start: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    evaluated_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime)

    __table_args__ = (
        UniqueConstraint("bridge_id", "name"),
        CheckConstraint(
            "state IN ('normal', 'pending', 'firing', 'resolved', 'no_data', 'error')", name="known_state"
        ),
        CheckConstraint(
            "indicator IN ('damage_score', 'di_percent', 'group_di_percent')", name="known_indicator"
        ),
        CheckConstraint("for_windows >= 1 AND min_passages >= 0", name="positive_counts"),
        CheckConstraint("no_data_after_s > 0 AND rejected_lookback_s > 0", name="positive_periods"),
    )


class AlertEvent(Base):
    """One state transition of a rule, with the values that caused it."""

    __tablename__ = "alert_events"

    id: Mapped[int] = mapped_column(BigIntPK, primary_key=True, autoincrement=True)
    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"))
    rule_id: Mapped[int] = mapped_column(ForeignKey("alert_rules.id", ondelete="CASCADE"))
    from_state: Mapped[str] = mapped_column(String(16))
    to_state: Mapped[str] = mapped_column(String(16))
    occurred_at: Mapped[datetime] = mapped_column(UTCDateTime)
    indicator: Mapped[str] = mapped_column(String(32))
    value: Mapped[float | None] = mapped_column(Float, nullable=True)
    threshold: Mapped[float | None] = mapped_column(Float, nullable=True)
    window_start: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    window_end: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    details: Mapped[dict[str, object]] = mapped_column(JSON, default=dict)
    notified: Mapped[bool] = mapped_column(Boolean, default=False)
    acknowledged_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    acknowledged_by: Mapped[str | None] = mapped_column(String(200), nullable=True)

    __table_args__ = (
        Index("ix_alert_events_bridge_occurred", "bridge_id", "occurred_at"),
        Index("ix_alert_events_rule", "rule_id"),
    )


class WebhookEndpoint(Base):
    """Where a bridge's alerts go. The secret is stored in clear: the server must sign with it
    (encryption at rest is left out)."""

    __tablename__ = "webhook_endpoints"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    bridge_id: Mapped[int] = mapped_column(ForeignKey("bridges.id", ondelete="CASCADE"))
    url: Mapped[str] = mapped_column(String(2000))
    description: Mapped[str] = mapped_column(String(500), default="")
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    status: Mapped[str] = mapped_column(String(16), default="active")
    status_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    secret: Mapped[str] = mapped_column(String(100))
    previous_secret: Mapped[str | None] = mapped_column(String(100), nullable=True)
    previous_secret_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime)

    __table_args__ = (
        CheckConstraint("status IN ('active', 'failing', 'disabled')", name="known_status"),
        Index("ix_webhook_endpoints_bridge", "bridge_id"),
    )


class WebhookDelivery(Base):
    """The outbox: one message for one endpoint, written in the transaction that made it.

    ``message_id`` is the ``webhook-id`` header, the same on every attempt; ``payload`` is
    the exact body, fixed when written, so every retry sends the same bytes.
    """

    __tablename__ = "webhook_deliveries"

    id: Mapped[int] = mapped_column(BigIntPK, primary_key=True, autoincrement=True)
    endpoint_id: Mapped[int] = mapped_column(ForeignKey("webhook_endpoints.id", ondelete="CASCADE"))
    event_id: Mapped[int | None] = mapped_column(
        BigInteger().with_variant(Integer(), "sqlite"),
        ForeignKey("alert_events.id", ondelete="CASCADE"),
        nullable=True,
    )
    message_id: Mapped[str] = mapped_column(String(64), unique=True)
    event_type: Mapped[str] = mapped_column(String(64))
    payload: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime] = mapped_column(UTCDateTime)
    lease_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    delivered_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    last_error: Mapped[str | None] = mapped_column(Text, nullable=True)

    __table_args__ = (
        CheckConstraint("status IN ('pending', 'delivered', 'failed', 'abandoned')", name="known_status"),
        # The delivery loop's claim scans only what is still to send.
        Index("ix_webhook_deliveries_status_next", "status", "next_attempt_at"),
        Index("ix_webhook_deliveries_endpoint", "endpoint_id"),
    )


class WebhookAttempt(Base):
    """One HTTP attempt of a delivery: status, latency, error."""

    __tablename__ = "webhook_attempts"

    id: Mapped[int] = mapped_column(BigIntPK, primary_key=True, autoincrement=True)
    delivery_id: Mapped[int] = mapped_column(
        BigInteger().with_variant(Integer(), "sqlite"),
        ForeignKey("webhook_deliveries.id", ondelete="CASCADE"),
    )
    endpoint_id: Mapped[int] = mapped_column(ForeignKey("webhook_endpoints.id", ondelete="CASCADE"))
    attempted_at: Mapped[datetime] = mapped_column(UTCDateTime)
    status_code: Mapped[int | None] = mapped_column(Integer, nullable=True)
    latency_ms: Mapped[float] = mapped_column(Float)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    succeeded: Mapped[bool] = mapped_column(Boolean, default=False)

    __table_args__ = (Index("ix_webhook_attempts_endpoint_id", "endpoint_id", "id"),)


# no_data asks for a bridge's newest processed passage at every tick: an index makes it
# a single index probe instead of a scan of the bridge's passages.
Index("ix_passages_bridge_processed", Passage.bridge_id, Passage.processed_at)

# GET /v1/bridges/{id} reads the bridge's latest passages that have an f1 (measured f1): without
# this partial index the backward scan of ix_passages_bridge_measured reads every passage of a
# bridge whose records carry no free-vibration tail (none has an f1), and sorts ties on id, on
# every request; under 200 clients that took PostgreSQL cores from the worker.
Index(
    "ix_passages_bridge_f1_recent",
    Passage.bridge_id,
    Passage.measured_at,
    Passage.id,
    postgresql_where=Passage.f1_hz.is_not(None),
    sqlite_where=Passage.f1_hz.is_not(None),
)
