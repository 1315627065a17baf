"""A study's figures, immutable."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["FALSE_ALARM_CHECK", "DetectionRow", "HealthyRow", "PresenceRow", "StudyResult"]

#: Scenario suffix of the false-alarm check's rows (`StudyConfig.false_alarm_windows`): the
#: same baseline as the scenario's own rows, more healthy one-day windows.
FALSE_ALARM_CHECK = "false-alarm check"


@dataclass(frozen=True)
class HealthyRow:
    """Healthy windows of one length, for one statistic.

    ``threshold`` is the alarm level for at most one false alarm a year: the empirical
    ``1 - L/365.25`` quantile of the healthy DI, or ``norm.isf(L/365.25)`` for the score.
    ``false_alarms_per_year`` is measured on the healthy windows against that threshold.
    """

    scenario: str
    statistic: str
    cutoff: str
    window_days: int
    n_windows: int
    mean: float
    sd: float
    p99: float
    threshold: float
    false_alarms_per_year: float
    n_false_alarms: int


@dataclass(frozen=True)
class DetectionRow:
    """Damaged windows of one length against the healthy threshold of the same statistic."""

    scenario: str
    statistic: str
    cutoff: str
    state: str
    f1_change_percent: float
    window_days: int
    n_windows: int
    mean: float
    p_detect: float


@dataclass(frozen=True)
class PresenceRow:
    """Multiple-presence passages of one kind and the share the record check flags."""

    kind: str
    n_passages: int
    detected_share: float


@dataclass(frozen=True)
class StudyResult:
    config: dict
    f1_hz: dict[str, float]
    healthy: tuple[HealthyRow, ...]
    detection: tuple[DetectionRow, ...]
    presence: tuple[PresenceRow, ...]
    n_crossings: int
    elapsed_s: float
    timings_s: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
