"""What the dashboard pages show, as view models: read-only, no HTTP, no SQL.

Alert rules, their states and events are read through app.alerts.manage, the same use cases
as the alerts API. A field with no data behind it (no rule, no calibrated baseline) is
``None``, and the pages say so instead of showing a number.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

import numpy as np
from numpy.typing import NDArray
from sqlalchemy.orm import Session

from app.alerts import manage as alerts
from app.alerts.indicators import Indicator, score_threshold_of
from app.analysis.damage_index import mean_and_std_from_sums
from app.analysis.static_estimate import filter_span_samples, moving_average_static
from app.clock import utc_now
from app.db.models import AlertEvent, AlertRule, Baseline, Bridge, DamageWindow, Passage
from app.db.repositories import dashboard as repo
from app.db.repositories.alerts import EventMarker
from app.db.repositories.baselines import baselines_by_ids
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
RECENT_ALERT_EVENTS = 20
#: Alert markers drawn at most (the newest of the range); a bridge has one event per state change.
MAX_ALERT_MARKERS = 2000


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
    damage_score: float | None = None
    #: The lowest trigger of the enabled di_percent rules (None: no such rule).
    di_threshold_percent: float | None = None
    #: The lowest trigger of the enabled damage_score rules ('auto': the active baseline's
    #: calibrated threshold); without such a rule, the calibrated threshold the API shows.
    score_threshold: float | None = None
    #: The most urgent state of the enabled rules (None: no enabled rule).
    alert_state: str | None = None
    rules: list[AlertRule] = field(default_factory=list)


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
    #: The newest events, newest first (the events table).
    alert_events: list[AlertEvent] = field(default_factory=list)
    #: The notified events of the time range, oldest first (the plots' markers).
    alert_markers: list[EventMarker] = field(default_factory=list)
    rule_names: dict[int, str] = field(default_factory=dict)
    #: Each rule's trigger as evaluated now ('auto' resolved; None: the rule waits).
    rule_thresholds: dict[int, float | None] = field(default_factory=dict)

    @property
    def alert_rules(self) -> list[AlertRule]:
        return self.overview.rules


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


def rule_threshold(rule: AlertRule, bridge: Bridge, baseline: Baseline | None) -> float | None:
    """The rule's trigger as its evaluation uses it ('auto': the baseline's calibrated score
    threshold, None while there is none)."""
    if rule.threshold_auto:
        return score_threshold_of(baseline, bridge.window_s)
    return rule.trigger_threshold


def _lowest(values: list[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return min(present) if present else None


def _thresholds(
    bridge: Bridge, rules: list[AlertRule], baseline: Baseline | None
) -> tuple[float | None, float | None]:
    """(DI threshold %, score threshold) of a bridge: the lowest trigger of its enabled rules
    on each indicator, the first to alarm; the score's falls back to the calibrated one."""
    enabled = [r for r in rules if r.enabled]
    di = _lowest([r.trigger_threshold for r in enabled if r.indicator == Indicator.DI_PERCENT])
    score_rules = [r for r in enabled if r.indicator == Indicator.DAMAGE_SCORE]
    if score_rules:
        score = _lowest([rule_threshold(r, bridge, baseline) for r in score_rules])
    else:
        score = score_threshold_of(baseline, bridge.window_s)
    return di, score


def overviews(session: Session, bridges: list[Bridge], now: datetime | None = None) -> list[BridgeOverview]:
    """The bridges-list figures of each bridge, in a fixed number of queries."""
    ids = [b.id for b in bridges]
    now = now or utc_now()
    latest = repo.latest_windows(session, ids)
    last = repo.last_measured_at(session, ids)
    today = repo.passages_since(session, ids, _day_start(now))
    counts = repo.status_counts(session, ("queued", "processing", "rejected"))
    rules = alerts.rules_by_bridge(session, ids)
    baselines = baselines_by_ids(session, [b.active_baseline_id for b in bridges if b.active_baseline_id])
    thresholds = {
        b.id: _thresholds(b, rules[b.id], baselines.get(b.active_baseline_id or 0)) for b in bridges
    }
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
            di_threshold_percent=thresholds[b.id][0],
            score_threshold=thresholds[b.id][1],
            alert_state=alerts.bridge_alert_state(rules[b.id]),
            rules=rules[b.id],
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
        alert_events=alerts.recent_events(session, bridge_id, RECENT_ALERT_EVENTS),
        alert_markers=alerts.marker_events(
            session, bridge_id, time_range.start, time_range.end, MAX_ALERT_MARKERS
        ),
        rule_names={rule.id: rule.name for rule in overview.rules},
        rule_thresholds={
            rule.id: rule_threshold(rule, bridge, views.active_baseline(session, bridge))
            for rule in overview.rules
        },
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
