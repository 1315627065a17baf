"""What a rule watches in a window, read through one function, and the score's threshold.

:data:`SCORE_COLUMN` names the window column of the calibrated damage score
(`app.analysis.damage_score`); a ``damage_score`` rule with ``threshold: "auto"`` uses the
active baseline's threshold, :func:`score_threshold_of`.
"""

from __future__ import annotations

from enum import StrEnum

from app.analysis.damage_score import MIN_PSEUDO_WINDOWS, false_alarm_probability, score_threshold
from app.db.models import Baseline
from app.db.repositories.alerts import WindowValues

#: The window column of the calibrated damage score.
SCORE_COLUMN = "damage_score"
#: The name under which the API shows the active baseline's threshold beside each window.
CALIBRATED_THRESHOLD_COLUMN = "damage_score_threshold"


class Indicator(StrEnum):
    DAMAGE_SCORE = "damage_score"
    DI_PERCENT = "di_percent"
    GROUP_DI_PERCENT = "group_di_percent"


def false_alarm_probability_of(baseline: Baseline, window_s: float) -> float:
    """The per-window false-alarm probability of the baseline's stated rate per bridge-year."""
    rate = baseline.false_alarms_per_year if baseline.false_alarms_per_year is not None else 1.0
    return false_alarm_probability(window_s, rate)


def score_threshold_of(baseline: Baseline | None, window_s: float) -> float | None:
    """The damage score above which a healthy window alarms at the baseline's stated rate.

    None without a baseline, for one built before the score existed (no calibration stored;
    a reprocess rebuilds it), or for one too small to calibrate (fewer than two windows'
    worth of passages): an ``auto`` rule then waits instead of alarming on an
    anti-conservative, uncalibrated score.
    """
    if baseline is None:
        return None
    return score_threshold_for(baseline.score_n_pseudo_windows, baseline.false_alarms_per_year, window_s)


def score_threshold_for(
    n_pseudo_windows: int | None, false_alarms_per_year: float | None, window_s: float
) -> float | None:
    """`score_threshold_of` from the baseline's two columns it depends on."""
    if (n_pseudo_windows or 0) < MIN_PSEUDO_WINDOWS:
        return None
    rate = false_alarms_per_year if false_alarms_per_year is not None else 1.0
    return score_threshold(false_alarm_probability(window_s, rate))


def indicator_value(window: WindowValues, indicator: str, sensor_group: str | None = None) -> float | None:
    """The rule's indicator in ``window``; None when the window has no value for it."""
    if indicator == Indicator.DI_PERCENT:
        return window.di_percent
    if indicator == Indicator.GROUP_DI_PERCENT:
        return (window.di_by_group_percent or {}).get(sensor_group or "")
    if indicator == Indicator.DAMAGE_SCORE:
        value = getattr(window, SCORE_COLUMN)
        return float(value) if value is not None else None
    raise ValueError(f"unknown indicator {indicator!r}")
