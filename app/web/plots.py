"""Plotly figures as plain dicts (data + layout), drawn in the browser by the bundled plotly.min.js.

Built by hand rather than through ``plotly.graph_objects``: validation there costs tens of ms a
figure, and the pages have a 300 ms budget. Every axis carries its unit; time axes are UTC and
say so (Plotly is given naive UTC strings, since it does not read zone offsets).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

import numpy as np

from app.services.dashboard import EventMarker, GroupPattern, PassagePage, WindowPoint
from app.services.views import BaselineDetailView

Figure = dict[str, Any]

#: Below this coverage a window's DI rests on few cells: drawn hollow and faint.
THIN_COVERAGE = 0.5
#: Samples drawn per trace at most (a 2,000-sample record is drawn whole).
MAX_TRACE_POINTS = 2000

_FONT = {"family": "system-ui, sans-serif", "size": 13}
_GROUP_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf"]
#: One look per alert state, told apart by shape as well as colour (for colour-blind readers).
ALERT_MARKER_STYLE: dict[str, dict[str, Any]] = {
    "firing": {"symbol": "triangle-up", "color": "#d62728", "size": 14},
    "resolved": {"symbol": "diamond", "color": "#2ca02c", "size": 12},
    "no_data": {"symbol": "square", "color": "#7f7f7f", "size": 11},
    "error": {"symbol": "x", "color": "#ff7f0e", "size": 13},
}


def utc_string(moment: datetime) -> str:
    return moment.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S")


def _layout(**kwargs: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "font": _FONT,
        "margin": {"l": 70, "r": 20, "t": 40, "b": 60},
        "legend": {"orientation": "h", "y": -0.2},
        "hovermode": "closest",
    }
    base.update(kwargs)
    return base


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _centre(start: datetime, end: datetime) -> datetime:
    return start + (end - start) / 2


def marker_position(event: EventMarker, text: Callable[[datetime], str] = utc_string) -> tuple[str, float]:
    """Where an alert event is drawn: (x, y) on its indicator's panel.

    x is its window's centre, as the trend's points are (an event without a window, no_data
    before any window counted, at its ``occurred_at``); y is the indicator's value that caused
    it, else its threshold (no value: the marker sits on the line it is judged against), else 0.
    """
    if event.window_start is not None and event.window_end is not None:
        x = text(_centre(event.window_start, event.window_end))
    else:
        x = text(event.occurred_at)
    for value in (event.value, event.threshold):
        if value is not None and math.isfinite(value):
            return x, value
    return x, 0.0


def alert_marker_traces(
    events: list[EventMarker], rule_names: dict[int, str], *, score_axis: str, di_axis: str
) -> list[dict[str, Any]]:
    """One scatter trace per (panel, state): damage-score events on the score panel, DI and
    group-DI events on the DI panel. ``customdata`` per marker: [event id, rule name, from state,
    threshold, acknowledgement]; the hover text is one template per trace, not a string per
    marker (a year of events would otherwise double the page)."""
    # Many events share a window: each time is formatted once (strftime dominated the figure).
    text = functools.cache(utc_string)
    panels: dict[tuple[str, str], list[EventMarker]] = {}
    for event in events:
        axis = score_axis if event.indicator == "damage_score" else di_axis
        panels.setdefault((axis, event.to_state), []).append(event)
    traces: list[dict[str, Any]] = []
    shown: set[str] = set()
    for (axis, state), members in sorted(panels.items()):
        style = ALERT_MARKER_STYLE.get(state, {"symbol": "star", "color": "#000", "size": 12})
        positions = [marker_position(e, text) for e in members]
        traces.append(
            {
                "type": "scatter",
                "mode": "markers",
                "name": f"alert: {state}",
                "legendgroup": f"alert-{state}",
                "showlegend": state not in shown,
                "x": [x for x, _ in positions],
                "y": [y for _, y in positions],
                "customdata": [
                    [
                        e.id,
                        rule_names.get(e.rule_id, f"rule {e.rule_id}"),
                        e.from_state,
                        e.threshold,
                        f"<br>acknowledged by {e.acknowledged_by}" if e.acknowledged_by else "",
                    ]
                    for e in members
                ],
                "hovertemplate": (
                    f"<b>{state}</b> (%{{customdata[2]}} → {state}): %{{customdata[1]}}<br>"
                    "value %{y:.2f}, threshold %{customdata[3]:.2f}<br>"
                    "window centre %{x} UTC%{customdata[4]}<extra></extra>"
                ),
                "marker": {
                    "symbol": style["symbol"],
                    "color": style["color"],
                    "size": style["size"],
                    "line": {"color": "#111", "width": 1},
                },
                "xaxis": "x",
                "yaxis": axis,
            }
        )
        shown.add(state)
    return traces


def _threshold_line(value: float, axis: str, colour: str, label: str) -> dict[str, Any]:
    return {
        "type": "line",
        "xref": "paper",
        "x0": 0,
        "x1": 1,
        "yref": axis,
        "y0": value,
        "y1": value,
        "line": {"color": colour, "dash": "dash", "width": 1.5},
        "name": label,
    }


def trend_figure(
    windows: list[WindowPoint],
    groups: list[str],
    *,
    threshold_percent: float | None = None,
    noise_floor_percent: float | None = None,
    score_threshold: float | None = None,
    alert_events: list[EventMarker] | None = None,
    rule_names: dict[int, str] | None = None,
) -> Figure:
    """Damage score per window on top, DI (overall and per group) in the middle, coverage
    below, on one UTC time axis; thin windows drawn hollow; alert events as markers on the
    panel of their indicator. ``data[0]`` is the overall DI."""
    mids = [utc_string(_centre(w.window_start, w.window_end)) for w in windows]
    coverage_pct = [None if w.coverage is None else 100.0 * w.coverage for w in windows]
    thin = [w.coverage is not None and w.coverage < THIN_COVERAGE for w in windows]
    hover = [
        f"{utc_string(w.window_start)}–{utc_string(w.window_end)} UTC<br>"
        f"passages {w.n_passages}, cells {w.n_cells}, coverage "
        + ("n/a" if w.coverage is None else f"{100 * w.coverage:.0f} %")
        for w in windows
    ]
    data: list[dict[str, Any]] = [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": "DI, all sensors",
            "x": mids,
            "y": [_finite(w.di_percent) for w in windows],
            "customdata": hover,
            "hovertemplate": "DI %{y:.2f} %<br>%{customdata}<extra></extra>",
            "line": {"color": "#111", "width": 2.5},
            "marker": {
                "size": 8,
                "color": ["#fff" if t else "#111" for t in thin],
                "line": {"color": "#111", "width": 1.5},
                "opacity": [0.45 if t else 1.0 for t in thin],
                "symbol": ["circle-open" if t else "circle" for t in thin],
            },
            "xaxis": "x",
            "yaxis": "y",
        }
    ]
    for i, group in enumerate(groups):
        data.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": f"DI, group {group}",
                "x": mids,
                "y": [_finite(w.di_by_group_percent.get(group)) for w in windows],
                "hovertemplate": f"group {group}: DI %{{y:.2f}} %<extra></extra>",
                "line": {"color": _GROUP_COLOURS[i % len(_GROUP_COLOURS)], "width": 1.2},
                "marker": {"size": 4},
                "xaxis": "x",
                "yaxis": "y",
            }
        )
    data.append(
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": "damage score",
            "x": mids,
            "y": [_finite(w.damage_score) for w in windows],
            "customdata": hover,
            "hovertemplate": "score %{y:.2f}<br>%{customdata}<extra></extra>",
            "line": {"color": "#6a3d9a", "width": 2},
            "marker": {
                "size": 7,
                "color": ["#fff" if t else "#6a3d9a" for t in thin],
                "line": {"color": "#6a3d9a", "width": 1.5},
                "symbol": ["circle-open" if t else "circle" for t in thin],
            },
            "xaxis": "x",
            "yaxis": "y3",
        }
    )
    data.append(
        {
            "type": "bar",
            "name": "coverage",
            "x": mids,
            "y": coverage_pct,
            "marker": {"color": ["#f0ad4e" if t else "#9ab" for t in thin]},
            "hovertemplate": "coverage %{y:.0f} %<extra></extra>",
            "xaxis": "x",
            "yaxis": "y2",
            "showlegend": True,
        }
    )
    data += alert_marker_traces(alert_events or [], rule_names or {}, score_axis="y3", di_axis="y")
    shapes = [
        _threshold_line(value, axis, colour, label)
        for value, axis, colour, label in (
            (threshold_percent, "y", "#d62728", "DI threshold"),
            (noise_floor_percent, "y", "#888", "noise floor"),
            (score_threshold, "y3", "#d62728", "score threshold"),
        )
        if value is not None and math.isfinite(value)
    ]
    layout = _layout(
        title={"text": "Damage score and damage index per window", "x": 0.01},
        xaxis={"title": {"text": "Window centre (UTC)"}, "type": "date", "anchor": "y2"},
        yaxis={"title": {"text": "DI (%)"}, "domain": [0.3, 0.63], "zeroline": True},
        yaxis2={"title": {"text": "Coverage (%)"}, "domain": [0.0, 0.2], "range": [0, 105]},
        yaxis3={"title": {"text": "Damage score (–)"}, "domain": [0.7, 1.0], "zeroline": True},
        shapes=shapes,
        height=700,
        bargap=0.1,
    )
    return {"data": data, "layout": layout}


def pattern_figure(groups: list[GroupPattern]) -> Figure:
    """DAF against speed per group (the paper's Figures 7-8): baseline mean ± std as a band,
    the period's per-sensor means as markers. Speeds in m/s (a second axis label gives km/h)."""
    data: list[dict[str, Any]] = []
    n = max(1, len(groups))
    gap = 0.06
    width = (1.0 - gap * (n - 1)) / n
    layout = _layout(
        title={"text": "DAF against speed, period vs baseline", "x": 0.01},
        height=420,
    )
    for i, g in enumerate(groups):
        axis = "" if i == 0 else str(i + 1)
        x_name, y_name = f"x{axis}", f"y{axis}"
        colour = _GROUP_COLOURS[i % len(_GROUP_COLOURS)]
        upper = [m + s for m, s in zip(g.baseline_mean_daf, g.baseline_std_daf, strict=True)]
        lower = [m - s for m, s in zip(g.baseline_mean_daf, g.baseline_std_daf, strict=True)]
        if g.speed_m_s:
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": g.speed_m_s + g.speed_m_s[::-1],
                    "y": upper + lower[::-1],
                    "fill": "toself",
                    "fillcolor": "rgba(120,120,120,0.2)",
                    "line": {"width": 0},
                    "name": f"baseline ± std, {g.group}",
                    "hoverinfo": "skip",
                    "showlegend": i == 0,
                    "legendgroup": "band",
                    "xaxis": x_name,
                    "yaxis": y_name,
                }
            )
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": g.speed_m_s,
                    "y": g.baseline_mean_daf,
                    "line": {"color": "#444", "width": 2},
                    "name": f"baseline mean, {g.group}",
                    "hovertemplate": "baseline %{y:.4f} at %{x:.2f} m/s<extra></extra>",
                    "showlegend": i == 0,
                    "legendgroup": "baseline",
                    "xaxis": x_name,
                    "yaxis": y_name,
                }
            )
        for code, (speeds, means, counts) in g.sensors.items():
            data.append(
                {
                    "type": "scatter",
                    "mode": "markers",
                    "x": speeds,
                    "y": means,
                    "customdata": counts,
                    "name": code,
                    "marker": {"size": 6, "color": colour, "opacity": 0.75},
                    "hovertemplate": f"{code}: DAF %{{y:.4f}} at %{{x:.2f}} m/s, n=%{{customdata}}<extra></extra>",
                    "showlegend": False,
                    "xaxis": x_name,
                    "yaxis": y_name,
                }
            )
        x0 = i * (width + gap)
        layout[f"xaxis{axis}"] = {
            "domain": [x0, x0 + width],
            "title": {"text": f"Speed (m/s), group {g.group}"},
            "anchor": y_name,
        }
        layout[f"yaxis{axis}"] = {
            "title": {"text": "DAF (–)" if i == 0 else ""},
            "anchor": x_name,
            **({"matches": "y"} if i else {}),
        }
    return {"data": data, "layout": layout}


def _thin_out(n: int) -> slice:
    step = max(1, math.ceil(n / MAX_TRACE_POINTS))
    return slice(None, None, step)


def passage_figure(page: PassagePage) -> Figure:
    """Total strain and the moving-average static estimate per sensor, one panel per group
    (the paper's Figure 5)."""
    groups = sorted({t.group or "?" for t in page.traces})
    data: list[dict[str, Any]] = []
    n = max(1, len(groups))
    gap = 0.08
    height = (1.0 - gap * (n - 1)) / n
    layout = _layout(
        title={"text": "Strain: total (thin) and static estimate (bold)", "x": 0.01},
        height=260 * n + 80,
    )
    cut = _thin_out(len(page.time_s))
    time = np.round(page.time_s[cut], 6).tolist()
    for row, group in enumerate(groups):
        axis = "" if row == 0 else str(row + 1)
        x_name, y_name = f"x{axis}", f"y{axis}"
        members = [t for t in page.traces if (t.group or "?") == group]
        for j, t in enumerate(members):
            colour = _GROUP_COLOURS[j % len(_GROUP_COLOURS)]
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": time,
                    "y": np.round(t.strain_microstrain[cut].astype(np.float64), 4).tolist(),
                    "name": f"{t.code} total",
                    "line": {"color": colour, "width": 1},
                    "opacity": 0.6,
                    "xaxis": x_name,
                    "yaxis": y_name,
                }
            )
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": time,
                    "y": np.round(t.static_microstrain[cut], 4).tolist(),
                    "name": f"{t.code} static",
                    "line": {"color": colour, "width": 2.5},
                    "xaxis": x_name,
                    "yaxis": y_name,
                }
            )
        top = 1.0 - row * (height + gap)
        layout[f"yaxis{axis}"] = {
            "domain": [top - height, top],
            "title": {"text": f"Strain (µε), group {group}"},
            "anchor": x_name,
        }
        layout[f"xaxis{axis}"] = {
            "title": {"text": "Time from record start (s)" if row == n - 1 else ""},
            "anchor": y_name,
            **({"matches": "x"} if row else {}),
        }
    return {"data": data, "layout": layout}


def baseline_figure(detail: BaselineDetailView) -> Figure:
    """The baseline's mean DAF ± std per sensor against speed, one trace per sensor."""
    data: list[dict[str, Any]] = []
    by_sensor: dict[str, list[Any]] = {}
    for b in detail.bins:
        by_sensor.setdefault(b.sensor_code, []).append(b)
    for i, (code, bins) in enumerate(by_sensor.items()):
        data.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": f"{code} ({bins[0].group})",
                "x": [(b.speed_low_m_s + b.speed_high_m_s) / 2 for b in bins],
                "y": [b.mean_daf for b in bins],
                "error_y": {"type": "data", "array": [b.std_daf for b in bins], "visible": True},
                "customdata": [b.count for b in bins],
                "hovertemplate": f"{code}: %{{y:.4f}} at %{{x:.2f}} m/s, n=%{{customdata}}<extra></extra>",
                "line": {"color": _GROUP_COLOURS[i % len(_GROUP_COLOURS)], "width": 1},
            }
        )
    layout = _layout(
        title={"text": "Baseline DAF per sensor (mean ± std)", "x": 0.01},
        xaxis={"title": {"text": "Speed, bin centre (m/s)"}},
        yaxis={"title": {"text": "DAF (–)"}},
        height=420,
    )
    return {"data": data, "layout": layout}
