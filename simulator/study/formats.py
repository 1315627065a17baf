"""A study's output: plain text, Markdown (docs/detection.md) and JSON."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

from simulator.study.results import DetectionRow, HealthyRow, StudyResult

__all__ = ["days_to_detection", "format_markdown", "format_result", "result_document"]

STATISTIC_NAMES = {
    "DI": "DI eq. (10), %",
    "score": "score",
    "score_T": "score, temperature-compensated",
    "score_Tb": "score, temperature bins, per-cell sd",
    "score_Tp": "score, temperature bins, pooled sd",
    "f1": "f1, Hz (alarm: a drop)",
    "f1_T": "f1 at reference temp., Hz",
}
F1_STATISTICS = ("f1", "f1_T")


def _digits(statistic: str) -> int:
    return 4 if statistic in F1_STATISTICS else 2


def _mean_sd(h: HealthyRow) -> str:
    """``mean ± sd``; for f1 the sd also as a percentage of the mean."""
    d = _digits(h.statistic)
    text = f"{_fmt(h.mean, d)} ± {_fmt(h.sd, d)}"
    if h.statistic in F1_STATISTICS and h.mean:
        text += f" ({100 * h.sd / h.mean:.3f} %)"
    return text


def _groups(result: StudyResult) -> list[tuple[str, str]]:
    return list(dict.fromkeys((h.scenario, h.cutoff) for h in result.healthy))


def days_to_detection(rows: list[DetectionRow], level: float = 0.9) -> str:
    """Shortest window length (days) whose detection probability reaches ``level``."""
    hits = sorted(r.window_days for r in rows if r.p_detect >= level)
    if hits:
        return str(hits[0])
    longest = max((r.window_days for r in rows), default=0)
    return f"> {longest}"


def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _healthy_lines(rows: list[HealthyRow], markdown: bool) -> list[str]:
    head = [
        "statistic",
        "window",
        "healthy mean ± sd",
        "99th pct (f1: 1st)",
        "threshold (≤ 1/yr)",
        "false alarms/yr (count/windows)",
    ]
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append(
            f"  {'statistic':<32}{'days':>5} {'mean ± sd':>28} {'p99':>8} {'thresh':>8} {'FA/yr':>8}  count"
        )
    for h in rows:
        name = STATISTIC_NAMES.get(h.statistic, h.statistic)
        d = _digits(h.statistic)
        cells = [
            name,
            f"{h.window_days} d",
            _mean_sd(h),
            _fmt(h.p99, d),
            _fmt(h.threshold, d),
            f"{_fmt(h.false_alarms_per_year)} ({h.n_false_alarms}/{h.n_windows})",
        ]
        if markdown:
            lines.append("| " + " | ".join(cells) + " |")
        else:
            lines.append(
                f"  {name:<32}{h.window_days:>5} {cells[2]:>28} {cells[3]:>8} {cells[4]:>8} {_fmt(h.false_alarms_per_year):>8}  "
                f"{h.n_false_alarms}/{h.n_windows}"
            )
    return lines


def _days_of(rows: list[DetectionRow]) -> tuple[int, ...]:
    """The window lengths a scenario was evaluated at (the confounded one has fewer)."""
    return tuple(sorted({r.window_days for r in rows}))


def _detection_lines(rows: list[DetectionRow], days: tuple[int, ...], markdown: bool) -> list[str]:
    by_key: dict[tuple[str, str], list[DetectionRow]] = {}
    for r in rows:
        by_key.setdefault((r.state, r.statistic), []).append(r)
    head = ["state", "f1 change", "statistic", *[f"P({d} d)" for d in days], "mean (1 d)", "days to 90 %"]
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append(
            f"  {'state':<20}{'df1':>8}  {'statistic':<32}"
            + "".join(f"{'P(' + str(d) + 'd)':>8}" for d in days)
            + f"{'mean 1d':>9}{'90% at':>8}"
        )
    for (state, stat), group in by_key.items():
        p = {r.window_days: r.p_detect for r in group}
        first = min(group, key=lambda r: r.window_days)
        cells = [
            state,
            f"{first.f1_change_percent:+.2f} %",
            STATISTIC_NAMES.get(stat, stat),
            *[_fmt(p.get(d, float("nan"))) for d in days],
            _fmt(first.mean, _digits(stat)),
            days_to_detection(group),
        ]
        if markdown:
            lines.append("| " + " | ".join(cells) + " |")
        else:
            lines.append(
                f"  {state:<20}{cells[1]:>8}  {cells[2]:<32}"
                + "".join(f"{c:>8}" for c in cells[3 : 3 + len(days)])
                + f"{cells[-2]:>9}{cells[-1]:>8}"
            )
    return lines


def _header(result: StudyResult) -> list[str]:
    c = result.config
    f1h = result.f1_hz["healthy"]
    return [
        f"Detection study: {c['days_baseline']}-day healthy baseline, {c['trucks_per_day']} trucks/day, "
        f"{c['healthy_windows']} healthy and {c['damaged_windows']} damaged windows per length, seed {c['seed']}",
        f"pools of {c['n_crossings']} crossings x {c['n_noise']} noise draws per (scenario, state); "
        f"{result.n_crossings} crossings in {result.elapsed_s:.0f} s "
        + "("
        + ", ".join(f"{k} {v:.0f} s" for k, v in result.timings_s.items())
        + ")",
        f"healthy f1 {f1h:.4f} Hz; strain noise {100 * c['noise_relative_to_peak']:g} % of the peak, white, 1 kHz",
    ]


def format_result(result: StudyResult) -> str:
    """Plain-text figures."""
    lines = _header(result)
    for scenario, cutoff in _groups(result):
        lines += ["", f"[{scenario}] pre-filter: {cutoff}"]
        lines += _healthy_lines(
            [h for h in result.healthy if h.scenario == scenario and h.cutoff == cutoff], False
        )
        det = [d for d in result.detection if d.scenario == scenario and d.cutoff == cutoff]
        if det:
            lines += _detection_lines(det, _days_of(det), False)
    if result.presence:
        lines += ["", "multiple presence: share flagged by the record check (app.analysis.presence)"]
        lines += [
            f"  {p.kind:<32}{p.n_passages:>6} crossings  {100 * p.detected_share:5.1f} %"
            for p in result.presence
        ]
    return "\n".join(lines) + "\n"


def format_markdown(result: StudyResult, discussion: str = "") -> str:
    """The figures as Markdown sections, with ``discussion`` (the doc's prose) first."""
    lines = [discussion.rstrip(), "", "## Figures (written by `shm-sim study --markdown`)", ""]
    lines += ["```", *_header(result), "```"]
    for scenario, cutoff in _groups(result):
        lines += ["", f"### {scenario}, pre-filter {cutoff}", ""]
        lines += _healthy_lines(
            [h for h in result.healthy if h.scenario == scenario and h.cutoff == cutoff], True
        )
        det = [d for d in result.detection if d.scenario == scenario and d.cutoff == cutoff]
        if det:
            lines += [""] + _detection_lines(det, _days_of(det), True)
    if result.presence:
        lines += [
            "",
            "### Multiple presence: share of passages the record check flags",
            "",
            "| kind | crossings | flagged |",
            "|---|---|---|",
        ]
        lines += [f"| {p.kind} | {p.n_passages} | {100 * p.detected_share:.1f} % |" for p in result.presence]
    return "\n".join(lines).lstrip("\n") + "\n"


def result_document(result: StudyResult) -> dict[str, Any]:
    """JSON-ready form (``--json``)."""
    return {
        "config": result.config,
        "f1_hz": result.f1_hz,
        "n_crossings": result.n_crossings,
        "elapsed_s": round(result.elapsed_s, 3),
        "timings_s": result.timings_s,
        "healthy": [asdict(h) for h in result.healthy],
        "detection": [asdict(d) for d in result.detection],
        "presence": [asdict(p) for p in result.presence],
    }
