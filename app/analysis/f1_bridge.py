"""A bridge's f1 from its passages: the start-up estimate, and the measured value against the one in use.

Both are `app.analysis.f1.aggregate_f1` (median-based outlier rejection, inverse-variance mean,
standard error widened by the Birge ratio) over per-passage estimates; they differ in which
passages and in what is decided from the result.

Start-up estimate (a bridge registered without ``f1_hz``)
---------------------------------------------------------
Over the passages held for it (every one received so far that has an f1), once at least
`F1_ESTIMATE_MIN_PASSAGES` have one. It is *stable*, and becomes the bridge's f1, when its
relative standard error is at most `F1_ESTIMATE_MAX_RELATIVE_SE`: 0.05 %, so that the estimate
is within 0.2 % of the truth at four standard errors (the filter span, ``p / f1`` rounded to an
odd count, moves by one step for about a 0.8 % change at 1 kHz and 4.24 Hz). On the synthetic
passages with 2 % noise and 2 s tails one passage's standard error is about 0.3 %, so 50 give
about 0.04 %: stable at the first look. A noisier bridge waits for more passages (the standard
error falls as ``1 / sqrt(n)``); one whose estimates scatter more than they claim waits too,
since the Birge ratio widens the error.

Measured against the one in use
-------------------------------
Over the latest `F1_MEASURED_PASSAGES` passages with an f1, reported once at least
`F1_MEASURED_MIN_PASSAGES` have one; a relative difference above `F1_MISMATCH_FRACTION` is a
mismatch (the MAF's span is set from the f1 in use, so a wrong one biases every DAF).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from app.analysis.f1 import aggregate_f1

__all__ = [
    "F1_ESTIMATE_MAX_RELATIVE_SE",
    "F1_ESTIMATE_MIN_PASSAGES",
    "F1_MEASURED_MIN_PASSAGES",
    "F1_MEASURED_PASSAGES",
    "F1_MISMATCH_FRACTION",
    "MeasuredF1",
    "StartupF1",
    "measured_against",
    "startup_estimate",
]

F1_ESTIMATE_MIN_PASSAGES = 50
F1_ESTIMATE_MAX_RELATIVE_SE = 0.0005
F1_MEASURED_PASSAGES = 50
F1_MEASURED_MIN_PASSAGES = 10
F1_MISMATCH_FRACTION = 0.02


@dataclass(frozen=True)
class StartupF1:
    """The start-up estimate over the passages held so far.

    Attributes
    ----------
    f1_hz, standard_error_hz : float or None
        The aggregate and its standard error, Hz; None while no passage has an f1.
    count : int
        Estimates retained by the aggregate.
    n_estimates : int
        Passages with an f1 looked at (before outlier rejection).
    stable : bool
        At least `F1_ESTIMATE_MIN_PASSAGES` estimates and a relative standard error at most
        `F1_ESTIMATE_MAX_RELATIVE_SE`.
    """

    f1_hz: float | None
    standard_error_hz: float | None
    count: int
    n_estimates: int
    stable: bool


@dataclass(frozen=True)
class MeasuredF1:
    """A bridge's f1 as its latest passages measure it, beside the one in use."""

    f1_hz: float
    standard_error_hz: float
    count: int  # estimates retained by the aggregate
    n_passages: int  # latest passages with an f1 looked at (at most F1_MEASURED_PASSAGES)
    difference_percent: float  # (measured - in use) / in use, percent
    mismatch: bool  # |difference| above F1_MISMATCH_FRACTION


def startup_estimate(
    estimates: Sequence[tuple[float, float]],
    *,
    min_passages: int = F1_ESTIMATE_MIN_PASSAGES,
    max_relative_se: float = F1_ESTIMATE_MAX_RELATIVE_SE,
) -> StartupF1:
    """The start-up estimate from (f1_hz, standard error) pairs, and whether it is stable.

    Examples
    --------
    Fifty estimates of 4.24 Hz at 0.3 % each: about 0.04 % together, stable.

    >>> result = startup_estimate([(4.24 * (1 + 0.003 * (-1) ** i), 0.003 * 4.24) for i in range(50)])
    >>> round(result.f1_hz, 4), result.count, result.stable
    (4.24, 50, True)
    >>> startup_estimate([(4.24, 0.0127)] * 49).stable
    False
    """
    if not estimates:
        return StartupF1(None, None, 0, 0, False)
    values, errors = zip(*estimates, strict=True)
    aggregate = aggregate_f1(list(values), list(errors))
    if aggregate.f1_hz is None or aggregate.standard_error_hz is None:
        return StartupF1(None, None, 0, len(estimates), False)
    stable = (
        len(estimates) >= min_passages and aggregate.standard_error_hz <= max_relative_se * aggregate.f1_hz
    )
    return StartupF1(aggregate.f1_hz, aggregate.standard_error_hz, aggregate.count, len(estimates), stable)


def measured_against(estimates: Sequence[tuple[float, float]], in_use_hz: float) -> MeasuredF1 | None:
    """The f1 measured by the latest passages' (f1_hz, standard error), against `in_use_hz`.

    None while fewer than `F1_MEASURED_MIN_PASSAGES` estimates are given.

    Examples
    --------
    >>> result = measured_against([(4.0, 0.01)] * 10, 4.24)
    >>> round(result.difference_percent, 2), result.mismatch
    (-5.66, True)
    """
    if len(estimates) < F1_MEASURED_MIN_PASSAGES:
        return None
    values, errors = zip(*estimates, strict=True)
    aggregate = aggregate_f1(list(values), list(errors))
    if aggregate.f1_hz is None or aggregate.standard_error_hz is None:
        return None
    difference = (aggregate.f1_hz - in_use_hz) / in_use_hz
    return MeasuredF1(
        f1_hz=aggregate.f1_hz,
        standard_error_hz=aggregate.standard_error_hz,
        count=aggregate.count,
        n_passages=len(estimates),
        difference_percent=100.0 * difference,
        mismatch=abs(difference) > F1_MISMATCH_FRACTION,
    )
