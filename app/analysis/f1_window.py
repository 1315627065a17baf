"""A window's f1 from running sums, so that it stays exact under incremental updates.

The worker adds each batch's passages to a window's sums in the same transaction as its DAF
accumulators; a reprocessing rebuilds them from scratch. With inverse-variance weights
``w_i = 1 / se_i^2`` a window keeps

* ``n``: estimates counted,
* ``S_w = sum w_i`` (1/Hz^2), ``S_wf = sum w_i f_i`` (1/Hz), ``S_wff = sum w_i f_i^2`` (1),

from which the weighted mean ``f = S_wf / S_w``, the chi-square of the estimates about it
``chi2 = S_wff - S_wf^2 / S_w`` and the standard error ``1 / sqrt(S_w)`` widened by the Birge
ratio ``sqrt(chi2 / (n - 1))`` when that exceeds 1 follow exactly: the same numbers as
`app.analysis.f1.aggregate_f1` on the window's passages whenever that rejects no outlier.

What sums cannot do is `aggregate_f1`'s outlier rejection against the median (a median is not
a sum). The choice made: the per-passage checks of `app.analysis.f1.estimate_f1` (SNR, cycles,
convergence, band, damping) are the only rejection; a passage they reject has no f1 and never
enters the sums, and an outlier that passes them widens the standard error through the Birge
ratio instead of being hidden. Precision: the chi-square is a difference of two sums of order
``n (f / se)^2`` times ``chi2 / n``; at ``f / se = 10^3`` and float64 it keeps about ten
significant digits, at ``10^5`` five, far more than a standard error needs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "F1Sums",
    "f1_from_sum_columns",
    "f1_from_sums",
    "f1_sums",
    "mean_from_sum_columns",
    "mean_from_sums",
]


class F1Sums(NamedTuple):
    """Inverse-variance sums of some f1 estimates (module docstring).

    A named tuple: a page of a year's windows builds one per window.

    Attributes
    ----------
    n_estimates : int
        Estimates summed.
    sum_weight_per_hz2 : float
        ``sum 1 / se_i^2``, 1/Hz^2.
    sum_weighted_per_hz : float
        ``sum f_i / se_i^2``, 1/Hz.
    sum_weighted_sq : float
        ``sum f_i^2 / se_i^2``, dimensionless.
    """

    n_estimates: int
    sum_weight_per_hz2: float
    sum_weighted_per_hz: float
    sum_weighted_sq: float


def f1_sums(values_hz: ArrayLike, standard_errors_hz: ArrayLike) -> F1Sums:
    """Sums of the usable estimates: finite values with positive, finite standard errors.

    Parameters
    ----------
    values_hz, standard_errors_hz : array_like, shape (n,)
        Per-passage f1 and its standard error, Hz; NaN marks a passage without an estimate.

    Examples
    --------
    >>> f1_sums([4.0, np.nan, 4.25], [0.125, 0.125, 0.25])
    F1Sums(n_estimates=2, sum_weight_per_hz2=80.0, sum_weighted_per_hz=324.0, sum_weighted_sq=1313.0)
    """
    values = np.asarray(values_hz, dtype=np.float64).ravel()
    errors = np.asarray(standard_errors_hz, dtype=np.float64).ravel()
    if values.shape != errors.shape:
        raise ValueError(f"values and errors differ in shape: {values.shape} vs {errors.shape}")
    usable = np.isfinite(values) & np.isfinite(errors) & (errors > 0)
    f, w = values[usable], 1.0 / errors[usable] ** 2
    wf = w * f
    return F1Sums(int(f.size), float(w.sum()), float(wf.sum()), float(wf @ f))


def f1_from_sums(sums: F1Sums) -> tuple[float | None, float | None]:
    """Weighted mean f1 and its (Birge-widened) standard error from the sums, Hz.

    Returns
    -------
    f1_hz, standard_error_hz : float or None
        None, None when no estimate was summed.

    Examples
    --------
    Two estimates 4.0 +- 0.125 and 4.25 +- 0.25 Hz: weights 64 and 16, mean 4.05 Hz; chi2 =
    64 * 0.05^2 + 16 * 0.2^2 = 0.8, Birge ratio sqrt(0.8) < 1, so the standard error stays
    1 / sqrt(80). Spread them to 4.0 and 4.5: mean 4.1, chi2 = 0.64 + 2.56 = 3.2, Birge ratio
    sqrt(3.2), standard error sqrt(3.2 / 80) = 0.2.

    >>> f, se = f1_from_sums(F1Sums(2, 80.0, 324.0, 1313.0))
    >>> round(f, 9), round(se, 9)
    (4.05, 0.111803399)
    >>> f, se = f1_from_sums(f1_sums([4.0, 4.5], [0.125, 0.25]))
    >>> round(f, 9), round(se, 9)
    (4.1, 0.2)
    """
    if sums.n_estimates <= 0 or not sums.sum_weight_per_hz2 > 0:
        return None, None
    mean_hz = sums.sum_weighted_per_hz / sums.sum_weight_per_hz2
    standard_error_hz = 1.0 / math.sqrt(sums.sum_weight_per_hz2)
    if sums.n_estimates > 1:
        chi2 = sums.sum_weighted_sq - sums.sum_weighted_per_hz * mean_hz
        birge = math.sqrt(max(chi2, 0.0) / (sums.n_estimates - 1))
        standard_error_hz *= max(1.0, birge)
    return mean_hz, standard_error_hz


def f1_from_sum_columns(
    n_estimates: Sequence[int],
    sum_weight_per_hz2: Sequence[float],
    sum_weighted_per_hz: Sequence[float],
    sum_weighted_sq: Sequence[float],
) -> tuple[list[float | None], list[float | None]]:
    """`f1_from_sums` of many windows at once, from the columns of their sums: the same floats.

    One numpy pass instead of a Python call per window (a page holds a year of them); every
    step is an exactly rounded float64 operation, so each value equals `f1_from_sums`'s.

    >>> f1_from_sum_columns([2, 0, 1], [80.0, 0.0, 64.0], [324.0, 0.0, 256.0], [1313.0, 0.0, 1024.0])
    ([4.05, None, 4.0], [0.11180339887498948, None, 0.125])
    """
    n = np.asarray(n_estimates, dtype=np.int64)
    w = np.asarray(sum_weight_per_hz2, dtype=np.float64)
    wf = np.asarray(sum_weighted_per_hz, dtype=np.float64)
    wf2 = np.asarray(sum_weighted_sq, dtype=np.float64)
    usable = ((n > 0) & (w > 0)).tolist()
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_hz = wf / w
        standard_error_hz = 1.0 / np.sqrt(w)
        birge = np.sqrt(np.maximum(wf2 - wf * mean_hz, 0.0) / (n - 1))
        # fmax: max(1.0, nan) is 1.0 in Python, as in fmax, where np.maximum gives nan.
        standard_error_hz = np.where(n > 1, standard_error_hz * np.fmax(1.0, birge), standard_error_hz)
    means = [m if u else None for m, u in zip(mean_hz.tolist(), usable, strict=True)]
    errors = [e if u else None for e, u in zip(standard_error_hz.tolist(), usable, strict=True)]
    return means, errors


def mean_from_sums(count: int, total: float) -> float | None:
    """``total / count``, None when nothing was counted.

    >>> mean_from_sums(4, 46.0), mean_from_sums(0, 0.0)
    (11.5, None)
    """
    return total / count if count > 0 else None


def mean_from_sum_columns(counts: Sequence[int], totals: Sequence[float]) -> list[float | None]:
    """`mean_from_sums` of many windows, from the columns of their sums.

    >>> mean_from_sum_columns([4, 0], [46.0, 0.0])
    [11.5, None]
    """
    return [mean_from_sums(count, total) for count, total in zip(counts, totals, strict=True)]
