"""A calibrated damage score per window, beside the paper's DI, from the same cell statistics.

Why a second number. Equation (10) sums ``|mean_window - mean_baseline|`` over cells, so noise
alone gives it a positive floor that shrinks as more passages fall in each bin: the healthy DI
of a day of traffic is not the healthy DI of a week, and no fixed threshold holds. The score
weighs each cell by how well its two means are known and is calibrated on the healthy data, so
its healthy distribution is the same whatever the traffic volume or the window length.

The statistic. For a (sensor ``s``, velocity bin ``j``) cell with ``n_w`` window passages of
mean DAF ``m_w`` and ``n_b`` baseline passages of mean ``m_b``::

    z_sj = (m_w - m_b) / (sigma_s * sqrt(1/n_w + 1/n_b))

where ``sigma_s`` is sensor ``s``'s pooled within-bin standard deviation of DAF in the
baseline (a passage's scatter about its bin's mean: vehicle, road and noise). With healthy,
independent, normal DAFs each ``z`` is standard normal and ``Q = sum z**2`` over the ``k`` used
cells is chi-square with ``k`` degrees of freedom. Sensors are not independent (one truck
excites them all), so ``Q`` is over-dispersed; the baseline's own passages measure by how much:
the calibration gives the first three cumulants of ``Q`` per used cell, ``E[Q] = mean_z2 * k``,
``Var[Q] = 2 * dispersion * k`` and ``k3[Q] = 8 * third_cumulant * k`` (each 1 per cell for
independent standard normal cells; cumulants of independent blocks add, so they scale with ``k``),
and ``Q`` is read as a shifted scaled chi-square ``c + a * chi2(nu)`` with those three cumulants
(Pearson's three-moment approximation of a quadratic form, as in Imhof 1961, section 4):
``a = k3 / (4 k2)``, ``nu = 8 k2**3 / k3**2``, ``c = k1 - a nu``. Why three and not two: correlated
sensors make ``Q`` a sum of chi-squares with unequal weights, whose upper tail is heavier than
that of the scaled chi-square with the same mean and variance (Satterthwaite's two-moment
reading, ``c = 0``): in ``shm-sim study``'s reference setting (10 Hz pre-filter, 10,000 one-day
windows against each of 8 baselines) the healthy ``Q`` of a day has a skewness of about 0.4 where
the two-moment fit implies 0.24, and with cumulants from 2,000 pseudo-windows the two-moment
reading gave 1.8 false alarms a year for the stated 1, the three-moment one 1.2 (1.0 with the
windows' own cumulants; ``bench/study_score_tail.py`` on 16 other baselines: 1.79 and 1.12). A calibration stored without a third
cumulant (``None``) is read with two moments. The p-value is ``P(c + a * chi2(nu) >= Q)`` (below
``Q``'s mean, see `q_upper_tail`), and the **score** is the standard normal quantile of
``1 - p``: a healthy window's score is N(0, 1) whatever ``k`` is, and a threshold is one number,
``norm.isf(alpha)`` for a false-alarm probability ``alpha`` per window (2.78 for one false
alarm a year with daily windows). Squares, not signed differences, since damage raises the DAF
at some speeds and lowers it at others.

Assumptions: the window's passages and the baseline's are independent draws of the same
vehicle class; within a bin a sensor's DAF scatter does not depend on the speed (pooled
``sigma_s``); the over-dispersion from the sensors' correlation is the same in every window
(it is a property of the bridge and its gauges, measured once per baseline). The threshold is
in the far tail (``alpha`` = 0.0027 for a day), so the cumulants' sampling error matters: an
under-estimated variance or third cumulant lowers the effective threshold more than an
over-estimate raises it, so noisy moments raise the average false-alarm rate. Hence 2,000
pseudo-windows by default (the variance to about 5 %, measured: with 400 the study's one-day
rate was about 1.5 a year with three moments, with 2,000 about 1.2).

Per-cell standardisation (``per_cell_sd``). The pooled ``sigma_s`` assumes a sensor's DAF
scatters alike in every cell. Where it does not, ``z**2`` is too large in the noisy cells and too
small in the quiet ones; the calibration averages that over the cells a pseudo-window of the
baseline's own passages falls in, so it holds only for windows that fall in the same cells. A
window that does not (in ``shm-sim study``, a summer window compared in the spring baseline's
warmest temperature bins) scores high on a healthy bridge (docs/detection.md measures it). With
``per_cell_sd`` each cell is standardised by its own baseline sd ``s_sj`` (``n_b - 1`` degrees of
freedom): ``t = (m_w - m_b) / (s_sj sqrt(1/n_w + 1/n_b))`` is Student's t for normal DAFs, and is
mapped to the standard normal z with the same tail probability, so ``E[z**2]`` is 1 in every cell
whatever its scatter or its counts (a cell needs 3 baseline passages). The calibration records
which standardisation it was measured with, and a score must use the same one. It assumes
normal DAFs within a cell, and each cell's sd carries its own sampling error, shared by every
window compared with that baseline, so one baseline's false-alarm rate spreads more than with
the pooled sd (docs/detection.md gives both).

The guard (``tail_guard``). The cumulants describe ``Q`` averaged over baselines, and a threshold
read from them holds the stated rate on average: one baseline's rate is another matter. Its
pseudo-windows are drawn from its own passages, so they meet the baseline's own scatter, while
real windows meet the population's; a baseline that happened to scatter a little less than the
population alarms more often than stated, and the cumulants' own sampling
error (2,000 pseudo-windows) adds to it. In ``shm-sim study``'s reference setting the unguarded
reading gave 5 to 62 false alarms in 10,000 one-day windows against 27.4 stated, 9 of 16
baselines over the stated rate (``bench/study_score_tail.py --crossings 2800 --pools 4
--baselines 4 --seed 1``). This is the estimated-parameter
problem of control charts, and the remedy here is Gandy and Kvaloy's (2013, Scand. J. Stat. 40,
647-668): bootstrap the Phase I data and raise the threshold until the conditional false-alarm
rate is at most the stated one with a chosen confidence. Each of `GUARD_DRAWS` draws resamples
(a) the baseline's passages, the baseline standing for the population, giving the ratio of real
windows' ``E[Q]`` to its pseudo-windows' (`_baseline_error_ratios`, ``Q`` scaling with it), and
(b) the pseudo-windows, giving the cumulants' error; the factor the draw's threshold needs is
``ratio * q_stated / q_drawn`` at the stated per-window probability, and the guard is its
`GUARD_CONFIDENCE` (95 %) quantile, at least 1. A window's ``Q`` is divided by the guard before
its tail is read, so the threshold stays ``norm.isf(alpha)`` and the score stays comparable across
bridges; a healthy window's score sits a little below N(0, 1) (docs/detection.md gives its
mean). Measured with the same command: 1 of 16 baselines over the stated rate, 0.57 false
alarms a year over 160,000 windows, against 1.12 unguarded (at 90 %: 2 of 16 and 0.64; at 99 %:
0 of 16 and 0.47). 95 %, the customary one-sided confidence, was chosen on those baselines, not
on the study's. With ``per_cell_sd`` the guard covers (b) only:
the cells' own sd error is what the t-to-z mapping weighs, and (a)'s model would count it twice.

The noise floor. With the same model, a healthy cell's ``|m_w - m_b|`` has the expectation
``sqrt(2/pi) * sigma_s * sqrt(1/n_w + 1/n_b)``; put through equation (10)'s averaging over the
cells the DI uses, this is the DI a healthy bridge shows with this window's cell counts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse, special, stats

from app.analysis.damage_index import mean_and_std_from_sums

__all__ = [
    "GUARD_CONFIDENCE",
    "MIN_PSEUDO_WINDOWS",
    "UNCALIBRATED",
    "DamageScore",
    "ScoreCalibration",
    "WindowsDamageScore",
    "calibrate_score",
    "damage_score",
    "damage_scores",
    "di_noise_floor_percent",
    "di_noise_floor_percents",
    "false_alarm_probability",
    "pooled_residual_sd",
    "q_upper_tail",
    "score_threshold",
]

#: Largest score reported: p-values below ~1e-300 are not meaningful in float64.
MAX_SCORE = 37.0
#: Pseudo-windows a calibration needs before its moments are trusted.
MIN_PSEUDO_WINDOWS = 200
SECONDS_PER_YEAR = 365.25 * 86_400.0


@dataclass(frozen=True)
class ScoreCalibration:
    """Healthy moments of ``Q`` per used cell, measured on a baseline's own passages.

    Attributes
    ----------
    mean_z2 : float
        ``E[Q] / k``: 1 for independent cells with a well-estimated ``sigma``.
    dispersion : float
        ``Var[Q] / (2 k)``: 1 for independent cells; larger when sensors are correlated.
    n_pseudo_windows : int
        Healthy pseudo-windows the moments come from (0: theoretical, uncalibrated).
    passages_per_window : int
        Passages per pseudo-window (the bridge's usual window).
    third_cumulant : float or None
        ``k3[Q] / (8 k)``: 1 for independent cells; larger when sensors are correlated (a heavier
        upper tail than ``dispersion`` alone implies). None (calibrations stored before it was
        measured) or not positive: ``Q`` is read with its first two cumulants.
    per_cell_sd : bool
        How the cells were standardised (module docstring, 'Per-cell standardisation'): False,
        by each sensor's pooled sd; True, by each cell's own baseline sd through Student's t. A
        score must standardise its cells as its calibration did (`damage_scores` checks).
    tail_guard : float
        ``Q`` is divided by it before its tail is read: at least 1, chosen so that with
        `GUARD_CONFIDENCE` a healthy window's false-alarm rate against this baseline is at most
        the stated one, whatever the baseline's own sampling error (module docstring, 'The
        guard'). 1: the plug-in reading (calibrations stored before it existed).
    """

    mean_z2: float
    dispersion: float
    n_pseudo_windows: int
    passages_per_window: int
    third_cumulant: float | None = None
    per_cell_sd: bool = False
    tail_guard: float = 1.0

    @property
    def calibrated(self) -> bool:
        return self.n_pseudo_windows >= MIN_PSEUDO_WINDOWS


UNCALIBRATED = ScoreCalibration(
    mean_z2=1.0, dispersion=1.0, n_pseudo_windows=0, passages_per_window=0, third_cumulant=1.0
)
"""The independent-cells model: anti-conservative for correlated sensors; use a calibration."""


@dataclass(frozen=True)
class DamageScore:
    """The score of one window (overall or one sensor group).

    Attributes
    ----------
    score : float or None
        Standard-normal equivalent of the p-value (N(0, 1) when healthy); None without cells.
    p_value : float or None
        Chance that a healthy window shows a ``Q`` at least this large.
    q : float
        Sum of squared cell z-scores.
    n_cells : int
        Cells in ``Q``.
    """

    score: float | None
    p_value: float | None
    q: float
    n_cells: int


def false_alarm_probability(window_s: float, false_alarms_per_year: float = 1.0) -> float:
    """Per-window false-alarm probability for a rate per bridge-year.

    Examples
    --------
    >>> round(false_alarm_probability(86_400.0), 6)
    0.002738
    """
    if window_s <= 0 or false_alarms_per_year <= 0:
        raise ValueError("window_s and false_alarms_per_year must be positive")
    return min(0.5, false_alarms_per_year * window_s / SECONDS_PER_YEAR)


def score_threshold(false_alarm_probability_per_window: float) -> float:
    """The score above which a healthy window alarms with the given probability.

    Examples
    --------
    >>> round(score_threshold(0.05), 3)
    1.645
    """
    if not 0.0 < false_alarm_probability_per_window < 1.0:
        raise ValueError("the probability must be in (0, 1)")
    return float(stats.norm.isf(false_alarm_probability_per_window))


def pooled_residual_sd(
    baseline_count: ArrayLike, baseline_std: ArrayLike, axis: int = -1
) -> NDArray[np.float64]:
    """Each sensor's within-bin DAF standard deviation, pooled over its bins.

    Parameters
    ----------
    baseline_count : array_like of int, shape (n_sensors, n_bins)
    baseline_std : array_like, shape (n_sensors, n_bins)
        Sample standard deviation (ddof=1) per cell; NaN or anything where count < 2.
    axis : int
        The bin axis.

    Returns
    -------
    ndarray, shape (n_sensors,)
        ``sqrt(sum (n-1) s**2 / sum (n-1))`` over cells with ``n >= 2``; NaN where none.

    Examples
    --------
    >>> pooled_residual_sd([[3, 5]], [[0.01, 0.02]]).round(5)
    array([0.01732])
    """
    n = np.asarray(baseline_count, dtype=np.float64)
    s = np.asarray(baseline_std, dtype=np.float64)
    dof = np.where((n >= 2) & np.isfinite(s), n - 1.0, 0.0)
    ss = np.where(dof > 0, dof * np.nan_to_num(s) ** 2, 0.0)
    total_dof = dof.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total_dof > 0, np.sqrt(ss.sum(axis=axis) / total_dof), np.nan)


def _cell_z(
    window_count: NDArray[np.float64],
    window_mean: NDArray[np.float64],
    baseline_count: NDArray[np.float64],
    baseline_mean: NDArray[np.float64],
    residual_sd: NDArray[np.float64],
    min_window_passages: int,
    min_baseline_passages: int,
    per_cell_sd: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Each cell's z and whether it is used.

    ``residual_sd`` is per sensor, shape (n_sensors,) or (n_windows, n_sensors), or with
    ``per_cell_sd`` each cell's own baseline sd, shaped like ``baseline_count``: then the
    cell's t, on ``n_b - 1`` degrees of freedom, is mapped to the normal z of the same tail
    probability (module docstring, 'Per-cell standardisation').
    """
    sd = residual_sd if per_cell_sd else residual_sd[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        used = (
            (window_count >= min_window_passages)
            & (baseline_count >= max(min_baseline_passages, 3 if per_cell_sd else 1))
            & np.isfinite(window_mean)
            & np.isfinite(baseline_mean)
            & np.isfinite(sd)
            & (sd > 0)
        )
    z = np.zeros(used.shape)
    if not used.any():
        return z, used

    # Only the used cells are computed: with temperature bins most cells of a window are empty.
    def at(values: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.broadcast_to(values, used.shape)[used]

    n_w, n_b = at(window_count), at(baseline_count)
    t = (at(window_mean) - at(baseline_mean)) / (at(sd) * np.sqrt(1.0 / n_w + 1.0 / n_b))
    if per_cell_sd:
        # The lower tail of -|t| keeps precision far out, where 1 - cdf would round to 0.
        t = -np.sign(t) * special.ndtri(special.stdtr(n_b - 1.0, -np.abs(t)))
    z[used] = t
    return z, used


def damage_score(
    window_count: ArrayLike,
    window_mean: ArrayLike,
    baseline_count: ArrayLike,
    baseline_mean: ArrayLike,
    residual_sd: ArrayLike,
    sensor_groups: Sequence[str],
    calibration: ScoreCalibration = UNCALIBRATED,
    *,
    min_window_passages: int = 1,
    min_baseline_passages: int = 3,
) -> tuple[DamageScore, dict[str, DamageScore]]:
    """The window's damage score overall and per sensor group.

    Parameters
    ----------
    window_count, window_mean : array_like, shape (n_sensors, n_bins)
        Passages and mean DAF of the window per cell (mean NaN where empty).
    baseline_count, baseline_mean : array_like, shape (n_sensors, n_bins)
        The same for the baseline.
    residual_sd : array_like, shape (n_sensors,) or (n_sensors, n_bins)
        `pooled_residual_sd` of the baseline; or, for a calibration with ``per_cell_sd``, each
        cell's own baseline sd (ddof=1, NaN where fewer than 2 passages).
    sensor_groups : sequence of str, length n_sensors
    calibration : ScoreCalibration
        From `calibrate_score` on the baseline's passages.
    min_window_passages, min_baseline_passages : int
        Passages a cell needs on each side to count (the z of a cell with one window passage is
        as valid as any: its variance says so).

    Returns
    -------
    overall : DamageScore
    by_group : dict of str to DamageScore

    Examples
    --------
    Two cells, each one baseline standard error of the difference away (z = 1, Q = 2):

    >>> overall, _ = damage_score([[4, 4]], [[1.1, 1.1]], [[4, 4]], [[1.0, 1.0]],
    ...                           [0.1 / (0.5 ** 0.5) / 1.0], ["A"])
    >>> round(overall.q, 6), overall.n_cells
    (2.0, 2)
    >>> round(overall.p_value, 4)  # chi-square with 2 dof: exp(-Q/2)
    0.3679
    """
    w_count = np.asarray(window_count, dtype=np.float64)
    if len(sensor_groups) != w_count.shape[0]:
        raise ValueError("sensor_groups needs one entry per sensor row")
    # One window is a batch of one: the statistic has a single implementation, `damage_scores`.
    many = damage_scores(
        w_count[np.newaxis],
        np.asarray(window_mean, dtype=np.float64)[np.newaxis],
        baseline_count,
        baseline_mean,
        residual_sd,
        sensor_groups,
        calibration,
        min_window_passages=min_window_passages,
        min_baseline_passages=min_baseline_passages,
    )
    overall = _one_score(many.score[0], many.p_value[0], many.q[0], many.n_cells[0])
    by_group = {
        g: _one_score(
            many.score_by_group[0, j],
            many.p_value_by_group[0, j],
            many.q_by_group[0, j],
            many.n_cells_by_group[0, j],
        )
        for j, g in enumerate(many.groups)
    }
    return overall, by_group


def _one_score(score: float, p_value: float, q: float, n_cells: int) -> DamageScore:
    if n_cells == 0:
        return DamageScore(score=None, p_value=None, q=0.0, n_cells=0)
    return DamageScore(score=float(score), p_value=float(p_value), q=float(q), n_cells=int(n_cells))


@dataclass(frozen=True)
class WindowsDamageScore:
    """`damage_score` of many windows at once; NaN scores and p-values where a window has no cell.

    Attributes
    ----------
    score, p_value, q : ndarray, shape (n_windows,)
    n_cells : ndarray of int, shape (n_windows,)
    groups : tuple of str
        Sensor groups in order of first appearance.
    score_by_group, p_value_by_group, q_by_group, n_cells_by_group : ndarray, shape (n_windows, n_groups)
    """

    score: NDArray[np.float64]
    p_value: NDArray[np.float64]
    q: NDArray[np.float64]
    n_cells: NDArray[np.int64]
    groups: tuple[str, ...]
    score_by_group: NDArray[np.float64]
    n_cells_by_group: NDArray[np.int64]
    p_value_by_group: NDArray[np.float64]
    q_by_group: NDArray[np.float64]


def q_upper_tail(q: ArrayLike, n_cells: ArrayLike, calibration: ScoreCalibration) -> NDArray[np.float64]:
    """``P(Q_healthy >= q)`` for ``Q`` over ``n_cells`` cells, read with the calibration's cumulants.

    Three cumulants (module docstring): ``Q ~ c + a chi2(nu)`` with ``a = k3 / (4 k2)``,
    ``nu = 8 k2**3 / k3**2``, ``c = k1 - a nu``, for ``q`` at or above the mean ``k1``; below it
    the two-cumulant lower tail, scaled to meet that reading at ``k1``. Two cumulants throughout
    (``c = 0``, Satterthwaite) when the calibration has no positive third cumulant. ``q`` is
    first divided by the calibration's ``tail_guard``.

    Examples
    --------
    Independent cells (`UNCALIBRATED`): the chi-square's own tail, exp(-Q/2) for two cells.

    >>> round(float(q_upper_tail(2.0, 2, UNCALIBRATED)), 4)
    0.3679
    """
    q_guarded = np.asarray(q, dtype=np.float64) / calibration.tail_guard
    return _tails(q_guarded, np.asarray(n_cells), calibration)[0]


def _tails(
    q: NDArray[np.float64], n_cells: NDArray[np.int64], calibration: ScoreCalibration
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(``P(Q >= q)``, ``P(Q < q)``) of `q_upper_tail`, each computed directly (no ``1 - p``
    rounding in either tail)."""
    cells = np.maximum(n_cells, 1).astype(np.float64)
    k1 = calibration.mean_z2 * cells
    k2 = 2.0 * calibration.dispersion * cells
    scale2 = k2 / (2.0 * k1)  # two cumulants: Satterthwaite's scaled chi-square
    dof2 = 2.0 * k1**2 / k2
    x2 = np.maximum(q, 0.0) / scale2 / 2.0
    third = calibration.third_cumulant
    if third is None or not np.isfinite(third) or third <= 0:
        return np.asarray(special.gammaincc(dof2 / 2.0, x2)), np.asarray(special.gammainc(dof2 / 2.0, x2))
    k3 = 8.0 * third * cells
    scale = k3 / (4.0 * k2)
    dof = 8.0 * k2**3 / k3**2
    shift = k1 - scale * dof
    x3 = np.maximum(q - shift, 0.0) / scale / 2.0
    # Below the mean the fitted shift c would put a floor under Q (p = 1 for Q <= c, a score of
    # minus infinity for a healthy window): there the two-cumulant lower tail is used, scaled to
    # join the three-cumulant reading at the mean (continuous and monotone). Alarms, in the upper
    # tail, are unaffected.
    below_at_mean = special.gammainc(dof / 2.0, np.maximum(k1 - shift, 0.0) / scale / 2.0)
    lower_low = (
        below_at_mean * special.gammainc(dof2 / 2.0, x2) / special.gammainc(dof2 / 2.0, k1 / scale2 / 2.0)
    )
    low = q < k1
    upper = np.where(low, 1.0 - lower_low, special.gammaincc(dof / 2.0, x3))
    lower = np.where(low, lower_low, special.gammainc(dof / 2.0, x3))
    return np.asarray(upper), np.asarray(lower)


def _scores_from_q(
    q: NDArray[np.float64], k: NDArray[np.int64], calibration: ScoreCalibration
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(score, p-value) of ``Q`` over ``k`` cells (`q_upper_tail`), NaN where ``k == 0``.

    The score is ``-ndtri(p)``, taken as ``ndtri(P(Q < q))`` in the lower half so a low ``Q`` is
    not lost to ``1 - p`` rounding. Scores are bounded to +-MAX_SCORE on both sides: p = 1 (Q = 0,
    a window identical to its baseline) is a score of minus infinity, which JSON cannot carry.
    """
    p, lower = _tails(q / calibration.tail_guard, k, calibration)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.clip(np.where(lower < p, special.ndtri(lower), -special.ndtri(p)), -MAX_SCORE, MAX_SCORE)
    empty = k == 0
    return np.where(empty, np.nan, score), np.where(empty, np.nan, p)


def damage_scores(
    window_count: ArrayLike,
    window_mean: ArrayLike,
    baseline_count: ArrayLike,
    baseline_mean: ArrayLike,
    residual_sd: ArrayLike,
    sensor_groups: Sequence[str],
    calibration: ScoreCalibration = UNCALIBRATED,
    *,
    min_window_passages: int = 1,
    min_baseline_passages: int = 3,
) -> WindowsDamageScore:
    """`damage_score` of every window in one pass (a year of windows without a Python loop).

    ``window_count`` and ``window_mean`` have shape (n_windows, n_sensors, n_bins); the other
    arguments are those of `damage_score`, shared by every window.

    Examples
    --------
    The two-cell example of `damage_score`, and an empty window beside it:

    >>> s = damage_scores([[[4, 4]], [[0, 0]]], [[[1.1, 1.1]], [[np.nan, np.nan]]], [[4, 4]],
    ...                   [[1.0, 1.0]], [0.1 / (0.5 ** 0.5) / 1.0], ["A"])
    >>> s.q.round(6).tolist(), s.n_cells.tolist(), s.p_value.round(4).tolist()
    ([2.0, 0.0], [2, 0], [0.3679, nan])
    """
    w_count = np.asarray(window_count, dtype=np.float64)
    if w_count.ndim != 3 or len(sensor_groups) != w_count.shape[1]:
        raise ValueError("window arrays are (n_windows, n_sensors, n_bins), one group per sensor")
    b_count = np.asarray(baseline_count, dtype=np.float64)
    sd = np.asarray(residual_sd, dtype=np.float64)
    if calibration.per_cell_sd:
        if sd.shape != b_count.shape:
            raise ValueError("a per-cell calibration needs each cell's sd, shaped like the baseline counts")
    elif sd.size != w_count.shape[1]:
        raise ValueError("a pooled calibration needs one sd per sensor (its calibration is not per cell)")
    else:
        sd = sd.reshape(-1)
    z, used = _cell_z(
        w_count,
        np.asarray(window_mean, dtype=np.float64),
        b_count,
        np.asarray(baseline_mean, dtype=np.float64),
        sd,
        min_window_passages,
        min_baseline_passages,
        calibration.per_cell_sd,
    )
    q_by_sensor = (z**2).sum(axis=2)
    k_by_sensor = used.sum(axis=2)
    groups = tuple(dict.fromkeys(sensor_groups))
    member = np.array([[g == h for h in sensor_groups] for g in groups], dtype=np.float64).reshape(
        len(groups), -1
    )
    q_by_group = q_by_sensor @ member.T
    k_by_group = (k_by_sensor @ member.T).round().astype(np.int64)
    q, k = q_by_sensor.sum(axis=1), k_by_sensor.sum(axis=1).astype(np.int64)
    score, p_value = _scores_from_q(q, k, calibration)
    score_by_group, p_by_group = _scores_from_q(q_by_group, k_by_group, calibration)
    return WindowsDamageScore(
        score, p_value, q, k, groups, score_by_group, k_by_group, p_by_group, q_by_group
    )


def di_noise_floor_percents(
    window_count: ArrayLike,
    baseline_count: ArrayLike,
    baseline_mean: ArrayLike,
    residual_sd: ArrayLike,
    used: ArrayLike,
) -> NDArray[np.float64]:
    """`di_noise_floor_percent` of every window: arrays of shape (n_windows, n_sensors, n_bins)
    for the window's counts and its used cells; NaN for a window without a used cell.

    Examples
    --------
    >>> di_noise_floor_percents([[[4]], [[4]]], [[4]], [[1.1]], [0.05], [[[True]], [[False]]]).round(1)
    array([28.2,  nan])
    """
    mask = np.asarray(used, dtype=bool)
    n_w = np.asarray(window_count, dtype=np.float64)
    n_b = np.asarray(baseline_count, dtype=np.float64)
    increment = np.abs(np.asarray(baseline_mean, dtype=np.float64) - 1.0)
    sd = np.asarray(residual_sd, dtype=np.float64).reshape(-1, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        expected = np.sqrt(2.0 / np.pi) * sd * np.sqrt(1.0 / n_w + 1.0 / n_b) / increment
        expected = np.where(mask, expected, 0.0)
        cells = mask.sum(axis=2)
        per_sensor = expected.sum(axis=2) / cells  # NaN for a sensor without a used cell
        sensors = (cells > 0).sum(axis=1)
        return np.where(sensors > 0, np.nansum(per_sensor, axis=1) / sensors * 100.0, np.nan)


def di_noise_floor_percent(
    window_count: ArrayLike,
    baseline_count: ArrayLike,
    baseline_mean: ArrayLike,
    residual_sd: ArrayLike,
    used: ArrayLike,
) -> float | None:
    """The DI (equation (10)) a healthy bridge would show over these cells, percent.

    Parameters
    ----------
    window_count, baseline_count, baseline_mean : array_like, shape (n_sensors, n_bins)
    residual_sd : array_like, shape (n_sensors,)
    used : array_like of bool, shape (n_sensors, n_bins)
        The cells the DI uses.

    Returns
    -------
    float or None
        None when no cell is used.

    Examples
    --------
    One cell, 4 passages on each side, sd 0.05, baseline DAF 1.1:
    sqrt(2/pi) * 0.05 * sqrt(1/2) / 0.1 * 100 = 28.2 %.

    >>> round(di_noise_floor_percent([[4]], [[4]], [[1.1]], [0.05], [[True]]), 1)
    28.2
    """
    floor = di_noise_floor_percents(
        np.asarray(window_count, dtype=np.float64)[np.newaxis],
        baseline_count,
        baseline_mean,
        residual_sd,
        np.asarray(used, dtype=bool)[np.newaxis],
    )[0]
    return None if np.isnan(floor) else float(floor)


def _passage_cell_matrix(
    daf: NDArray[np.float64], cell_of_passage: NDArray[np.int64], n_bins: int
) -> sparse.csr_matrix:
    """Each passage's 1, DAF and DAF**2 in its (sensor, bin) cells, NaN left out.

    Shape (n_passages, 3 * n_sensors * n_bins): columns ``[count | sum | sum of squares]``, each
    block in (sensor, bin) order. A set of passages' cell sums is a row of ``W @ X`` for the
    set's 0/1 incidence row ``W``: sparse products, not a gather of every pseudo-window's DAFs.
    """
    n_passages, n_sensors = daf.shape
    finite = np.isfinite(daf)
    rows = np.broadcast_to(np.arange(n_passages)[:, None], daf.shape)[finite]
    cells = (np.arange(n_sensors)[None, :] * n_bins + cell_of_passage[:, None])[finite]
    values = daf[finite]
    block = n_sensors * n_bins
    return sparse.csr_matrix(
        (
            np.concatenate([np.ones_like(values), values, values * values]),
            (np.tile(rows, 3), np.concatenate([cells, cells + block, cells + 2 * block])),
        ),
        shape=(n_passages, 3 * block),
    )


#: Entries per batch of pseudo-windows (bounds the calibration's memory to tens of MB).
_CALIBRATION_BATCH_ENTRIES = 2_000_000
#: Chance that a baseline's guarded false-alarm rate is at most the stated one (module docstring).
GUARD_CONFIDENCE = 0.95
#: Bootstrap draws behind a guard.
GUARD_DRAWS = 200


@dataclass(frozen=True)
class _BaselineCells:
    """A baseline's passages as `_passage_cell_matrix`, and their cell sums."""

    x: sparse.csr_matrix
    shape: tuple[int, int, int]  # (3, n_sensors, n_bins): count, sum, sum of squares
    n_passages: int
    totals: NDArray[np.float64]  # shape ``shape``: every passage's sums, each counted once

    def weighted(self, weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """Cell sums with each passage counted ``weights[:, i]`` times: shape (n_draws, 3, n_sensors,
        n_bins) for ``weights`` of shape (n_passages, n_draws)."""
        return np.asarray(self.x.T @ weights).T.reshape(weights.shape[1], *self.shape)


def _baseline_cells(daf: NDArray[np.float64], velocity_bin: NDArray[np.int64]) -> _BaselineCells:
    _, cell_of_passage = np.unique(velocity_bin, return_inverse=True)
    n_bins = int(cell_of_passage.max()) + 1
    x = _passage_cell_matrix(daf, cell_of_passage, n_bins)
    shape = (3, daf.shape[1], n_bins)
    return _BaselineCells(x, shape, daf.shape[0], np.asarray(x.sum(axis=0)).reshape(shape))


def _cumulants(
    qs: NDArray[np.float64], ks: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(mean_z2, dispersion, third_cumulant) of `calibrate_score` from pseudo-windows' ``Q`` and
    ``k``, along the last axis (so a stack of resamples is one call)."""
    k_total = ks.sum(axis=-1)
    mean_z2 = qs.sum(axis=-1) / k_total
    excess = qs - mean_z2[..., None] * ks
    dispersion = np.maximum((excess**2).sum(axis=-1) / (2.0 * k_total), 1e-6)
    return mean_z2, dispersion, (excess**3).sum(axis=-1) / (8.0 * k_total)


def _q_quantile(
    alpha: float,
    n_cells: float,
    mean_z2: NDArray[np.float64],
    dispersion: NDArray[np.float64],
    third_cumulant: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The healthy ``Q`` over ``n_cells`` cells exceeded with probability ``alpha``, as `_tails`
    reads it (three cumulants where the third is positive, else two)."""
    k1 = mean_z2 * n_cells
    k2 = 2.0 * dispersion * n_cells
    k3 = 8.0 * np.where(third_cumulant > 0, third_cumulant, np.nan) * n_cells
    scale = k3 / (4.0 * k2)
    dof = 8.0 * k2**3 / k3**2
    three = k1 - scale * dof + scale * stats.chi2.isf(alpha, dof)
    two = k2 / (2.0 * k1) * stats.chi2.isf(alpha, 2.0 * k1**2 / k2)
    return np.asarray(np.where(np.isfinite(three), three, two))


def _baseline_error_ratios(
    cells: _BaselineCells,
    passages_per_window: int,
    n_draws: int,
    rng: np.random.Generator,
    min_window_passages: int,
    min_baseline_passages: int,
) -> NDArray[np.float64]:
    """Bootstrap draws of ``E[Q]`` of real windows over ``E[Q]`` of the baseline's pseudo-windows.

    In each draw the baseline's passages are resampled (Poisson(1) counts) into a baseline*,
    and the baseline stands for the population: windows drawn from the population meet the
    baseline*'s cell means and sds, while pseudo-windows of the baseline* meet its own scatter
    (module docstring, 'The guard'). Per cell, with ``n_w`` the window's expected passages::

        real = (s**2 / n_w + (m* - m)**2) / (sd*_z**2 (1/n_w + 1/n*))
        pseudo = (s*^2 / n_w + s*^2 / n*) / (sd*_z**2 (1/n_w + 1/n*))

    (``sd*_z`` the baseline*'s pooled sd of the cell's sensor), each weighed by the chance that a
    window uses the cell.
    """
    count, total, total_sq = cells.totals
    mean, sd = mean_and_std_from_sums(count, total, total_sq)
    var = sd**2
    share = count / cells.n_passages
    window_count = np.maximum(passages_per_window * share, 1e-12)
    in_window = stats.binom.sf(min_window_passages - 1, passages_per_window, share)
    batch = max(1, _CALIBRATION_BATCH_ENTRIES // int(np.prod(cells.shape)))
    ratios = []
    for first in range(0, n_draws, batch):
        size = min(batch, n_draws - first)
        weights = rng.poisson(1.0, (cells.n_passages, size)).astype(np.float64)
        d_count, d_total, d_sq = np.moveaxis(cells.weighted(weights), 1, 0)
        d_mean, d_sd = mean_and_std_from_sums(d_count, d_total, d_sq)
        d_var = d_sd**2
        sd_var = pooled_residual_sd(d_count, d_sd)[..., None] ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            v = sd_var * (1.0 / window_count + 1.0 / d_count)
            real = (var / window_count + (d_mean - mean) ** 2) / v
            pseudo = d_var * (1.0 / window_count + 1.0 / d_count) / v
        used = (d_count >= min_baseline_passages) & np.isfinite(real) & np.isfinite(pseudo) & (sd_var > 0)
        weight = np.where(used, in_window, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):  # a draw with no used cell: NaN, dropped
            ratios.append(
                (weight * np.where(used, real, 0.0)).sum(axis=(1, 2))
                / (weight * np.where(used, pseudo, 0.0)).sum(axis=(1, 2))
            )
    return np.concatenate(ratios)


def _tail_guard(
    cells: _BaselineCells,
    qs: NDArray[np.float64],
    ks: NDArray[np.float64],
    passages_per_window: int,
    alpha: float,
    confidence: float,
    rng: np.random.Generator,
    min_window_passages: int,
    min_baseline_passages: int,
    per_cell_sd: bool,
) -> float:
    """The guard (module docstring): the ``confidence`` quantile over bootstrap draws of the
    factor by which the threshold of ``Q`` must rise so that the draw's false-alarm probability
    is at most ``alpha``; at least 1."""
    n_cells = float(ks.mean())
    q_stated = _q_quantile(alpha, n_cells, *(np.asarray(c) for c in _cumulants(qs, ks)))
    resampled = rng.integers(0, qs.size, (GUARD_DRAWS, qs.size))
    q_estimated = _q_quantile(alpha, n_cells, *_cumulants(qs[resampled], ks[resampled]))
    # With each cell's own sd the baseline's error is mostly its cells' sd error, which the
    # t-to-z mapping already weighs (on average over baselines); the ratio below, which ignores
    # that mapping, would count it again. Such a guard covers the cumulants' error only.
    population_over_baseline = (
        np.ones(GUARD_DRAWS)
        if per_cell_sd
        else _baseline_error_ratios(
            cells, passages_per_window, GUARD_DRAWS, rng, min_window_passages, min_baseline_passages
        )
    )
    needed = population_over_baseline * q_stated / q_estimated
    needed = needed[np.isfinite(needed)]
    return max(1.0, float(np.quantile(needed, confidence))) if needed.size else 1.0


def calibrate_score(
    daf: ArrayLike,
    velocity_bin: ArrayLike,
    passages_per_window: int,
    *,
    n_pseudo_windows: int = 2000,
    seed: int = 0,
    min_window_passages: int = 1,
    min_baseline_passages: int = 3,
    per_cell_sd: bool = False,
    false_alarm_probability_per_window: float = 1.0 / 365.25,
    guard_confidence: float | None = GUARD_CONFIDENCE,
) -> ScoreCalibration:
    """Measure the score's healthy cumulants on a baseline's own passages, and their guard.

    Each pseudo-window draws ``passages_per_window`` of the baseline's passages at random; the
    others are its baseline (so the two never share a passage, as a real window and its
    baseline do not), and ``Q`` and ``k`` are computed exactly as for a real window. With
    ``Q_r``, ``k_r`` of pseudo-window ``r`` and ``e_r = Q_r - mean_z2 * k_r``:
    ``mean_z2 = sum Q / sum k``, ``dispersion = sum e**2 / (2 sum k)``,
    ``third_cumulant = sum e**3 / (8 sum k)``.

    Parameters
    ----------
    daf : array_like, shape (n_passages, n_sensors)
        Each baseline passage's DAF per sensor (NaN where none).
    velocity_bin : array_like of int, shape (n_passages,)
    passages_per_window : int
        The bridge's usual passages per window (of the baseline's class).
    n_pseudo_windows : int
        Default 2000: the module docstring says why so many.
    seed : int
        For the random draws (a calibration is reproducible).
    min_window_passages, min_baseline_passages : int
        As in `damage_score`.
    per_cell_sd : bool
        Standardise each cell by its own sd (module docstring); the calibration records it.
    false_alarm_probability_per_window : float
        The stated rate per window (`false_alarm_probability`), which the guard holds.
    guard_confidence : float or None
        Confidence of the guard (module docstring, 'The guard'); None: no guard (1).

    Returns
    -------
    ScoreCalibration
        `UNCALIBRATED` (with ``n_pseudo_windows=0``) when the baseline is too small to split.
    """
    values = np.asarray(daf, dtype=np.float64)
    bins = np.asarray(velocity_bin, dtype=np.int64)
    m = int(passages_per_window)
    if m < 1 or values.shape[0] < 2 * m or n_pseudo_windows < 1:
        return replace(UNCALIBRATED, per_cell_sd=per_cell_sd)
    cells = _baseline_cells(values, bins)
    rng = np.random.default_rng(seed)
    qs, ks = _pseudo_window_q(
        cells, m, n_pseudo_windows, rng, min_window_passages, min_baseline_passages, per_cell_sd
    )
    if ks.sum() == 0:
        return replace(UNCALIBRATED, per_cell_sd=per_cell_sd)
    mean_z2, dispersion, third_cumulant = (float(c) for c in _cumulants(qs, ks))
    guard = 1.0
    if guard_confidence is not None:
        guard = _tail_guard(
            cells,
            qs,
            ks,
            m,
            false_alarm_probability_per_window,
            guard_confidence,
            rng,
            min_window_passages,
            min_baseline_passages,
            per_cell_sd,
        )
    return ScoreCalibration(
        mean_z2=mean_z2,
        dispersion=dispersion,
        n_pseudo_windows=n_pseudo_windows,
        passages_per_window=m,
        third_cumulant=third_cumulant,
        per_cell_sd=per_cell_sd,
        tail_guard=guard,
    )


def _pseudo_window_q(
    cells: _BaselineCells,
    passages_per_window: int,
    n_pseudo_windows: int,
    rng: np.random.Generator,
    min_window_passages: int,
    min_baseline_passages: int,
    per_cell_sd: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``Q`` and ``k`` of each of `calibrate_score`'s pseudo-windows."""
    m = passages_per_window
    x = cells.x
    all_count, all_sum, all_sq = cells.totals
    batch = max(1, min(_CALIBRATION_BATCH_ENTRIES // x.shape[1], _CALIBRATION_BATCH_ENTRIES // m))
    qs = np.empty(n_pseudo_windows)
    ks = np.empty(n_pseudo_windows)
    for first in range(0, n_pseudo_windows, batch):
        size = min(batch, n_pseudo_windows - first)
        chosen = np.stack([rng.choice(cells.n_passages, size=m, replace=False) for _ in range(size)])
        incidence = sparse.csr_matrix(
            (np.ones(size * m), chosen.ravel(), np.arange(0, size * m + 1, m)),
            shape=(size, cells.n_passages),
        )
        sums = (incidence @ x).toarray().reshape(size, *cells.shape)
        w_count, w_sum = sums[:, 0], sums[:, 1]
        b_count, b_sum, b_sq = all_count - w_count, all_sum - w_sum, all_sq - sums[:, 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            w_mean = w_sum / w_count
        b_mean, cell_sd = mean_and_std_from_sums(b_count, b_sum, b_sq)
        sd = cell_sd if per_cell_sd else pooled_residual_sd(b_count, cell_sd)  # else (size, n_sensors)
        z, used = _cell_z(
            w_count, w_mean, b_count, b_mean, sd, min_window_passages, min_baseline_passages, per_cell_sd
        )
        qs[first : first + size] = (z**2).sum(axis=(1, 2))
        ks[first : first + size] = used.sum(axis=(1, 2))
    return qs, ks
