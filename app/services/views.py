"""Reading baselines, damage-index windows and DAF patterns, as domain views.

The views are plain dataclasses (or the ORM rows themselves) whose attribute names are the
API's field names, so that a response model reads them directly.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from datetime import datetime
from typing import TypedDict, cast

import numpy as np
from sqlalchemy.orm import Session

from app.alerts.indicators import false_alarm_probability_of, score_threshold_of
from app.analysis.binning import bin_bounds_m_s
from app.analysis.damage_index import mean_and_std_from_sums
from app.analysis.damage_score import MIN_PSEUDO_WINDOWS
from app.analysis.f1_window import f1_from_sum_columns, mean_from_sum_columns
from app.db.models import Baseline, Bridge
from app.db.repositories.baselines import baseline_bins, baselines_after, count_bins, get_baseline
from app.db.repositories.windows import (
    StoredWindows,
    WindowRange,
    most_frequent_class,
    pattern_sums,
    versioned_windows_between,
    window_versions,
    windows_at,
    windows_between,
)
from app.errors import NotFound
from app.services.bridges import require_bridge_with_active_baseline
from app.services.window_cache import WindowViewCache


@dataclass(frozen=True)
class CalibrationView:
    """A baseline's damage-score calibration and the threshold it gives (API field names)."""

    calibrated: bool
    mean_z2: float | None
    dispersion: float | None
    third_cumulant: float | None
    tail_guard: float | None
    temperature_bin_width_c: float | None
    n_pseudo_windows: int
    passages_per_window: int
    false_alarms_per_year: float
    false_alarm_probability_per_window: float
    threshold: float | None


def calibration_view(bridge: Bridge, baseline: Baseline) -> CalibrationView:
    n_pseudo = baseline.score_n_pseudo_windows or 0
    return CalibrationView(
        calibrated=n_pseudo >= MIN_PSEUDO_WINDOWS,
        mean_z2=baseline.score_mean_z2,
        dispersion=baseline.score_dispersion,
        third_cumulant=baseline.score_third_cumulant,
        tail_guard=baseline.score_tail_guard,
        temperature_bin_width_c=baseline.score_temperature_bin_width_c,
        n_pseudo_windows=n_pseudo,
        passages_per_window=baseline.score_passages_per_window or 0,
        false_alarms_per_year=baseline.false_alarms_per_year if baseline.false_alarms_per_year else 1.0,
        false_alarm_probability_per_window=false_alarm_probability_of(baseline, bridge.window_s),
        threshold=score_threshold_of(baseline, bridge.window_s),
    )


@dataclass(frozen=True)
class BaselineSummary:
    id: int
    bridge_id: int
    name: str
    start: datetime
    end: datetime
    vehicle_class: str
    n_passages: int
    n_bins: int
    active: bool
    created_at: datetime
    calibration: CalibrationView


@dataclass(frozen=True)
class BaselineBinView:
    """A baseline's DAF statistics in one (sensor, velocity bin) cell."""

    sensor_code: str
    group: str
    velocity_bin: int
    speed_low_m_s: float
    speed_high_m_s: float
    count: int
    mean_daf: float
    std_daf: float


@dataclass(frozen=True)
class BaselineDetailView(BaselineSummary):
    bins: list[BaselineBinView]


class WindowView(TypedDict):
    """One stored DI window as the API shows it: stored values plus those derived from sums.

    A typed dict, not a dataclass: a page is a year of windows, and a frozen dataclass costs
    more than a dict both to build and for orjson to encode.
    """

    window_start: datetime
    window_end: datetime
    di_percent: float | None
    di_by_group_percent: dict[str, float | None]
    n_passages: int
    n_bins: int
    n_cells: int
    coverage: float | None
    baseline_id: int | None
    f1_hz: float | None
    f1_standard_error_hz: float | None
    f1_count: int
    mean_temperature_c: float | None
    di_noise_floor_percent: float | None
    damage_score: float | None
    damage_score_p_value: float | None
    damage_score_threshold: float | None
    damage_score_by_group: dict[str, float | None]


_WINDOW_VIEW_FIELDS = tuple(WindowView.__annotations__)


def window_views(windows: StoredWindows, damage_score_threshold: float | None) -> list[WindowView]:
    """The windows' views: their stored values, and their f1, standard error and mean
    temperature derived from the sums, column-wise.

    Each view is made by zipping the columns in `WindowView`'s field order: a page is a
    year of windows, and this reads no field by name, window by window.
    """
    f1_hz, f1_standard_error_hz = f1_from_sum_columns(
        windows.f1_count,
        windows.f1_sum_weight_per_hz2,
        windows.f1_sum_weighted_per_hz,
        windows.f1_sum_weighted_sq,
    )
    columns_in_view_order = (
        windows.window_start,
        windows.window_end,
        windows.di_percent,
        [groups or {} for groups in windows.di_by_group_percent],
        windows.n_passages,
        windows.n_bins,
        windows.n_cells,
        windows.coverage,
        windows.baseline_id,
        f1_hz,
        f1_standard_error_hz,
        windows.f1_count,
        mean_from_sum_columns(windows.temperature_count, windows.temperature_sum_c),
        windows.di_noise_floor_percent,
        windows.damage_score,
        windows.damage_score_p_value,
        itertools.repeat(damage_score_threshold, windows.n_windows),
        [groups or {} for groups in windows.damage_score_by_group],
    )
    return [
        cast(WindowView, dict(zip(_WINDOW_VIEW_FIELDS, values, strict=True)))
        for values in zip(*columns_in_view_order, strict=True)
    ]


@dataclass(frozen=True)
class WindowPage:
    """Stored windows of one bridge, oldest first; ``next_start`` resumes the listing."""

    bridge_id: int
    baseline: Baseline | None
    min_passages_per_bin: int
    min_dynamic_increment: float
    windows: list[WindowView]
    next_start: datetime | None
    damage_score_threshold: float | None = None


@dataclass(frozen=True)
class PatternCellView:
    sensor_code: str
    group: str
    velocity_bin: int
    speed_low_m_s: float
    speed_high_m_s: float
    count: int
    mean_daf: float | None
    std_daf: float | None
    baseline_count: int
    baseline_mean_daf: float | None
    baseline_std_daf: float | None


@dataclass(frozen=True)
class DafPatternView:
    bridge_id: int
    start: datetime | None
    end: datetime | None
    vehicle_class: str | None
    baseline: Baseline | None
    velocity_bin_m_s: float
    cells: list[PatternCellView]


def require_baseline(session: Session, bridge_id: int, baseline_id: int) -> Baseline:
    baseline = get_baseline(session, baseline_id)
    if baseline is None or baseline.bridge_id != bridge_id:
        raise NotFound(f"Bridge {bridge_id} has no baseline with id {baseline_id}.")
    return baseline


def baseline_summary(session: Session, bridge: Bridge, baseline: Baseline) -> BaselineSummary:
    return BaselineSummary(
        id=baseline.id,
        bridge_id=baseline.bridge_id,
        name=baseline.name,
        start=baseline.period_start,
        end=baseline.period_end,
        vehicle_class=baseline.vehicle_class,
        n_passages=baseline.n_passages,
        n_bins=count_bins(session, baseline.id),
        active=bridge.active_baseline_id == baseline.id,
        created_at=baseline.created_at,
        calibration=calibration_view(bridge, baseline),
    )


def list_baselines(
    session: Session, bridge: Bridge, after_id: int | None, limit: int
) -> list[BaselineSummary]:
    return [
        baseline_summary(session, bridge, b) for b in baselines_after(session, bridge.id, after_id, limit)
    ]


def baseline_detail(session: Session, bridge: Bridge, baseline: Baseline) -> BaselineDetailView:
    sensors = {s.id: s for s in bridge.sensors}
    bins = []
    for b in baseline_bins(session, baseline.id):
        low, high = bin_bounds_m_s(b.velocity_bin, bridge.velocity_bin_m_s)
        sensor = sensors[b.sensor_id]
        bins.append(
            BaselineBinView(
                sensor_code=sensor.code,
                group=sensor.sensor_group,
                velocity_bin=b.velocity_bin,
                speed_low_m_s=low,
                speed_high_m_s=high,
                count=b.count,
                mean_daf=b.mean_daf,
                std_daf=b.std_daf,
            )
        )
    summary = baseline_summary(session, bridge, baseline)
    return BaselineDetailView(**vars(summary), bins=bins)


def active_baseline(session: Session, bridge: Bridge) -> Baseline | None:
    if bridge.active_baseline_id is None:
        return None
    return get_baseline(session, bridge.active_baseline_id)


def damage_index_page(
    session: Session,
    bridge_id: int,
    start: datetime | None,
    end: datetime | None,
    cursor: datetime | None,
    limit: int,
) -> WindowPage:
    """Stored windows overlapping [start, end), oldest first; ``cursor`` resumes a listing.

    The views come from `WINDOW_VIEWS` where the window's row is unchanged since one was made
    (PostgreSQL); they are shared between requests, so read-only.
    """
    bridge, baseline = require_bridge_with_active_baseline(session, bridge_id)
    query = _PageQuery(
        # One window more than the page: whether another page follows, and where it starts.
        rows=WindowRange(
            bridge.id,
            # A cursor is the start of the first window not yet returned.
            start if cursor is None else (cursor if start is None else max(cursor, start)),
            end,
            limit + 1,
            from_start=cursor is not None,
        ),
        threshold=score_threshold_of(baseline, bridge.window_s),
    )
    views, next_start = _cached_window_views(session, query) or _read_page_once(session, query)
    return WindowPage(
        bridge_id=bridge.id,
        baseline=baseline,
        damage_score_threshold=query.threshold,
        min_passages_per_bin=bridge.min_passages_per_bin,
        min_dynamic_increment=bridge.min_dynamic_increment,
        windows=views,
        next_start=next_start,
    )


@dataclass(frozen=True)
class _PageQuery:
    """A page of a bridge's windows: the rows it reads and the score threshold it shows."""

    rows: WindowRange
    threshold: float | None

    @property
    def limit(self) -> int:
        return self.rows.limit - 1


#: This process's window views, keyed by their rows' versions (`app.services.window_cache`).
WINDOW_VIEWS: WindowViewCache[WindowView] = WindowViewCache()


def _page_of(windows: StoredWindows, query: _PageQuery) -> tuple[list[WindowView], datetime | None]:
    """The page's views of windows read for it, and the next page's start (None: the last page)."""
    next_start = windows.window_start[query.limit] if windows.n_windows > query.limit else None
    return window_views(windows.first(query.limit), query.threshold), next_start


def _read_page_once(session: Session, query: _PageQuery) -> tuple[list[WindowView], datetime | None]:
    """The page in one statement, nothing kept (SQLite: no row versions to key views by)."""
    return _page_of(windows_between(session, query.rows), query)


def _cached_window_views(
    session: Session, query: _PageQuery
) -> tuple[list[WindowView], datetime | None] | None:
    """The page's views and the next page's start, fetching only the windows whose rows
    changed since their views were made; None without row versions (SQLite).

    When most of the page changed (an activation rewrites every window) the page is read in
    one range statement, cheaper than naming each window. When a window changed between the
    versions' read and the windows', the page is read again in one statement, so that no
    page mixes two states of the bridge.
    """
    versions = window_versions(session, query.rows)
    if versions is None:
        return None
    limit, bridge_id = query.limit, query.rows.bridge_id
    next_start = versions[limit][0] if len(versions) > limit else None
    keys = [(bridge_id, start_us) for _, start_us, _ in versions[:limit]]
    stamps = [(version, query.threshold) for _, _, version in versions[:limit]]
    views = WINDOW_VIEWS.get_many(keys, stamps)
    missing = [i for i, view in enumerate(views) if view is None]
    if not missing:
        return cast(list[WindowView], views), next_start
    if len(missing) <= len(keys) // 2:
        stored, stored_versions = windows_at(session, bridge_id, [versions[i][0] for i in missing])
        if [version for _, version in stored_versions] == [stamps[i][0] for i in missing]:
            made = window_views(stored, query.threshold)
            WINDOW_VIEWS.put_many((keys[i], stamps[i], view) for i, view in zip(missing, made, strict=True))
            for i, view in zip(missing, made, strict=True):
                views[i] = view
            return cast(list[WindowView], views), next_start
    return _read_page_whole(session, query)


def _read_page_whole(session: Session, query: _PageQuery) -> tuple[list[WindowView], datetime | None]:
    """The page in one statement, its views kept for the next reads."""
    stored, versions = versioned_windows_between(session, query.rows)
    made, next_start = _page_of(stored, query)
    WINDOW_VIEWS.put_many(
        ((query.rows.bridge_id, start_us), (version, query.threshold), view)
        for (start_us, version), view in zip(versions[: query.limit], made, strict=True)
    )
    return made, next_start


def daf_pattern(
    session: Session,
    bridge: Bridge,
    start: datetime | None,
    end: datetime | None,
    vehicle_class: str | None,
) -> DafPatternView:
    """Mean DAF and count per sensor and bin in a period, beside the active baseline's."""
    baseline = active_baseline(session, bridge)
    chosen = vehicle_class or (
        baseline.vehicle_class if baseline else most_frequent_class(session, bridge.id)
    )
    sums = pattern_sums(session, bridge.id, start, end, chosen) if chosen else {}
    reference = (
        {(b.sensor_id, b.velocity_bin): b for b in baseline_bins(session, baseline.id)}
        if baseline is not None and baseline.vehicle_class == chosen
        else {}
    )
    order = {s.id: i for i, s in enumerate(bridge.sensors)}
    keys = sorted(sums.keys() | reference.keys(), key=lambda k: (order[k[0]], k[1]))
    empty = (0, 0.0, 0.0)
    counts = np.array([sums.get(k, empty)[0] for k in keys], dtype=np.int64)
    totals = np.array([sums.get(k, empty)[1] for k in keys], dtype=np.float64)
    totals_sq = np.array([sums.get(k, empty)[2] for k in keys], dtype=np.float64)
    means, stds = mean_and_std_from_sums(counts, totals, totals_sq)
    sensors = {s.id: s for s in bridge.sensors}
    cells = []
    for (sensor_id, velocity_bin), n, mean, std in zip(keys, counts, means, stds, strict=True):
        sensor = sensors[sensor_id]
        low, high = bin_bounds_m_s(velocity_bin, bridge.velocity_bin_m_s)
        ref = reference.get((sensor_id, velocity_bin))
        cells.append(
            PatternCellView(
                sensor_code=sensor.code,
                group=sensor.sensor_group,
                velocity_bin=velocity_bin,
                speed_low_m_s=low,
                speed_high_m_s=high,
                count=int(n),
                mean_daf=float(mean) if n else None,
                std_daf=float(std) if n else None,
                baseline_count=ref.count if ref else 0,
                baseline_mean_daf=ref.mean_daf if ref else None,
                baseline_std_daf=ref.std_daf if ref else None,
            )
        )
    return DafPatternView(
        bridge_id=bridge.id,
        start=start,
        end=end,
        vehicle_class=chosen,
        baseline=baseline,
        velocity_bin_m_s=bridge.velocity_bin_m_s,
        cells=cells,
    )
