"""What the dashboard pages show, as view models: read-only, no HTTP, no SQL.

The alerting and scoring parts of the product (damage score, DI threshold, noise floor,
alert state, events and rules) are built elsewhere; their fields here are ``None`` until
that data exists, and the pages say "not available yet" instead of showing a number.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

import numpy as np
from numpy.typing import NDArray
from sqlalchemy.orm import Session

from app.analysis.damage_index import mean_and_std_from_sums
from app.analysis.static_estimate import filter_span_samples, moving_average_static
from app.clock import utc_now
from app.db.models import Bridge, DamageWindow, Passage
from app.db.repositories import dashboard as repo
from app.db.repositories.bridges import list_bridges
from app.db.repositories.dashboard import WindowPoint
from app.db.repositories.passages import decode_trace_row
from app.services import views
from app.services.bridges import require_bridge
from app.services.passages import PassageView, get_passage

#: Time ranges offered on the bridge page, ending at the newest stored window.
RANGES: dict[str, timedelta | None] = {
    "1d": timedelta(days=1),
    "7d": timedelta(days=7),
    "30d": timedelta(days=30),
    "365d": timedelta(days=365),
    "all": None,
}
#: The last 30 days of data by default: what an operator reads first, and a year of
#: accumulators is not aggregated for every page view.
DEFAULT_RANGE = "30d"
#: The trend shows at most this many windows (the newest of the range).
MAX_TREND_WINDOWS = 5000
RECENT_PASSAGES = 20
MAX_BRIDGES_LISTED = 500


@dataclass(frozen=True)
class BridgeOverview:
    """One line of the bridges list."""

    bridge: Bridge
    latest_window: DamageWindow | None
    last_passage_at: datetime | None
    passages_today: int
    backlog: int  # queued + processing
    rejected: int
    has_baseline: bool
    # Not built yet: filled once the alerting and scoring data exist.
    damage_score: float | None = None
    di_threshold_percent: float | None = None
    alert_state: str | None = None


@dataclass(frozen=True)
class TimeRange:
    key: str  # one of RANGES, or "custom"
    start: datetime | None
    end: datetime | None
    first_window: datetime | None  # extent of all stored windows
    last_window_end: datetime | None


@dataclass(frozen=True)
class GroupPattern:
    """DAF against speed for one sensor group: the period's per-sensor means and the baseline's."""

    group: str
    speed_m_s: list[float]  # bin centres of the baseline series
    baseline_mean_daf: list[float]
    baseline_std_daf: list[float]
    sensors: dict[str, tuple[list[float], list[float], list[int]]]  # code -> (speed, mean DAF, count)


@dataclass(frozen=True)
class BridgePage:
    overview: BridgeOverview
    time_range: TimeRange
    windows: list[WindowPoint]
    truncated: bool
    groups: list[str]
    pattern: views.DafPatternView
    pattern_by_group: list[GroupPattern]
    baselines: list[views.BaselineSummary]
    recent_passages: list[Passage]
    noise_floor_percent: float | None = None
    alert_events: list[object] | None = None
    alert_rules: list[object] | None = None


@dataclass(frozen=True)
class SensorTrace:
    code: str
    group: str | None
    strain_microstrain: NDArray[np.floating]
    static_microstrain: NDArray[np.float64]
    daf: float | None


@dataclass(frozen=True)
class PassagePage:
    view: PassageView
    bridge: Bridge
    time_s: NDArray[np.float64]
    traces: list[SensorTrace]
    filter_span_samples: int
    vehicle_class: str | None = field(default=None)


def _day_start(moment: datetime) -> datetime:
    return moment.astimezone(UTC).replace(hour=0, minute=0, second=0, microsecond=0)


def overviews(session: Session, bridges: list[Bridge], now: datetime | None = None) -> list[BridgeOverview]:
    """The bridges-list figures of each bridge, in a fixed number of queries."""
    ids = [b.id for b in bridges]
    now = now or utc_now()
    latest = repo.latest_windows(session, ids)
    last = repo.last_measured_at(session, ids)
    today = repo.passages_since(session, ids, _day_start(now))
    counts = repo.status_counts(session, ("queued", "processing", "rejected"))
    return [
        BridgeOverview(
            bridge=b,
            latest_window=latest.get(b.id),
            last_passage_at=last.get(b.id),
            passages_today=today.get(b.id, 0),
            backlog=counts.get((b.id, "queued"), 0) + counts.get((b.id, "processing"), 0),
            rejected=counts.get((b.id, "rejected"), 0),
            has_baseline=b.active_baseline_id is not None,
            damage_score=getattr(latest.get(b.id), "damage_score", None),
        )
        for b in bridges
    ]


def bridges_overview(session: Session) -> list[BridgeOverview]:
    return overviews(session, list_bridges(session, after_id=None, limit=MAX_BRIDGES_LISTED))


def resolve_range(
    session: Session, bridge_id: int, key: str, start: datetime | None, end: datetime | None
) -> TimeRange:
    """A named range ends at the newest stored window (a quiet bridge still shows its data);
    an explicit start or end makes a custom range."""
    first, last_end = repo.window_extent(session, bridge_id)
    if start is not None or end is not None:
        return TimeRange("custom", start, end, first, last_end)
    if key not in RANGES:
        key = DEFAULT_RANGE
    span = RANGES[key]
    if span is None or last_end is None:
        return TimeRange(key, None, None, first, last_end)
    return TimeRange(key, last_end - span, last_end, first, last_end)


def _bin_centre(velocity_bin: int, width_m_s: float) -> float:
    return (velocity_bin + 0.5) * width_m_s


def pattern_by_group(pattern: views.DafPatternView, groups: list[str]) -> list[GroupPattern]:
    """Per group: each sensor's mean DAF per bin, and the baseline pooled over the group's sensors.

    Pooling: a sensor's baseline cell (n, mean, sample std) gives back its sum ``n·mean`` and sum
    of squares ``(n-1)·std² + n·mean²``; the group's sums are added over its sensors and turned
    into a mean and sample std by the same function as the DI uses.
    """
    width = pattern.velocity_bin_m_s
    result = []
    for group in groups:
        cells = [c for c in pattern.cells if c.group == group]
        sums: dict[int, list[float]] = {}
        sensors: dict[str, tuple[list[float], list[float], list[int]]] = {}
        for c in cells:
            if c.baseline_count and c.baseline_mean_daf is not None:
                n, m, s = c.baseline_count, c.baseline_mean_daf, c.baseline_std_daf or 0.0
                acc = sums.setdefault(c.velocity_bin, [0.0, 0.0, 0.0])
                acc[0] += n
                acc[1] += n * m
                acc[2] += (n - 1) * s * s + n * m * m
            if c.count and c.mean_daf is not None:
                speeds, means, counts = sensors.setdefault(c.sensor_code, ([], [], []))
                speeds.append(_bin_centre(c.velocity_bin, width))
                means.append(c.mean_daf)
                counts.append(c.count)
        bins = sorted(sums)
        if bins:
            arr = np.array([sums[b] for b in bins])
            mean, std = mean_and_std_from_sums(arr[:, 0], arr[:, 1], arr[:, 2])
        else:
            mean = std = np.zeros(0)
        result.append(
            GroupPattern(
                group=group,
                speed_m_s=[_bin_centre(b, width) for b in bins],
                baseline_mean_daf=[float(v) for v in mean],
                baseline_std_daf=[float(v) for v in std],
                sensors=sensors,
            )
        )
    return result


def sensor_groups(bridge: Bridge) -> list[str]:
    return sorted({s.sensor_group for s in bridge.sensors})


def bridge_page(
    session: Session,
    bridge_id: int,
    *,
    range_key: str = DEFAULT_RANGE,
    start: datetime | None = None,
    end: datetime | None = None,
) -> BridgePage:
    bridge = require_bridge(session, bridge_id)
    time_range = resolve_range(session, bridge_id, range_key, start, end)
    windows = repo.window_points(session, bridge_id, time_range.start, time_range.end, MAX_TREND_WINDOWS + 1)
    truncated = len(windows) > MAX_TREND_WINDOWS
    if truncated:
        windows = windows[1:]
    groups = sensor_groups(bridge)
    pattern = views.daf_pattern(session, bridge, time_range.start, time_range.end, None)
    overview = overviews(session, [bridge])[0]
    return BridgePage(
        overview=overview,
        noise_floor_percent=getattr(overview.latest_window, "di_noise_floor_percent", None),
        time_range=time_range,
        windows=windows,
        truncated=truncated,
        groups=groups,
        pattern=pattern,
        pattern_by_group=pattern_by_group(pattern, groups),
        baselines=views.list_baselines(session, bridge, None, 50),
        recent_passages=repo.recent_passages(session, bridge_id, RECENT_PASSAGES),
    )


def passage_page(session: Session, passage_id: int) -> PassagePage:
    """A passage's strain traces with the moving-average static estimate the worker uses."""
    view = get_passage(session, passage_id)
    passage = view.passage
    bridge = require_bridge(session, passage.bridge_id)
    # A bridge still estimating its f1 has none in use: draw the static estimate with the
    # passage's own measured f1, or none at all (a one-sample span is the record itself).
    reference_f1_hz = bridge.f1_hz if bridge.f1_hz is not None else passage.f1_hz
    span = passage.filter_span_samples or (
        filter_span_samples(passage.sampling_rate_hz, reference_f1_hz) if reference_f1_hz else 1
    )
    group_of = {s.code: s.sensor_group for s in bridge.sensors}
    trace = repo.get_trace(session, passage_id)
    traces: list[SensorTrace] = []
    if trace is not None:
        strain = decode_trace_row(trace, passage.n_samples)
        static = moving_average_static(strain, span)
        dafs = view.daf_by_code or {}
        traces = [
            SensorTrace(code, group_of.get(code), strain[i], static[i], dafs.get(code))
            for i, code in enumerate(trace.sensor_codes)
        ]
    time_s = np.arange(passage.n_samples, dtype=np.float64) / passage.sampling_rate_hz
    return PassagePage(
        view=view,
        bridge=bridge,
        time_s=time_s,
        traces=traces,
        filter_span_samples=span,
        vehicle_class=passage.vehicle_class,
    )


def baseline_page(
    session: Session, bridge_id: int, baseline_id: int
) -> tuple[Bridge, views.BaselineDetailView]:
    bridge = require_bridge(session, bridge_id)
    baseline = views.require_baseline(session, bridge_id, baseline_id)
    return bridge, views.baseline_detail(session, bridge, baseline)
