"""First natural frequency per passage from the free-vibration tail, and its window aggregate.

After the last axle leaves the span the bridge vibrates freely: each gauge records a sum of
decaying modes, the first mode dominating. ``f1`` is estimated from that tail, passage by passage;
a window's ``f1`` is a robust aggregate of the passages' estimates.

Where the tail starts
---------------------
The vendor's record layout (DESIGN "Processing a passage", paper section 3, ``simulator/output.py``)
puts sample 0 at the first axle's arrival on the entry support: the moving-average static estimate
relies on it (its odd padding makes the filtered record start at zero there). The last axle then
leaves the span at ``t_exit = (span_m + sum(axle_spacings_m)) / speed_m_s`` and the tail starts at
``ceil((t_exit + margin_s) * sampling_rate_hz)`` (`tail_start_index`). The margin (default 0.05 s)
absorbs the WIM speed error: 2.5 % on a 2 s crossing. Assumptions: constant speed over the span,
and the stated layout. For a record whose start is not at the entry (a pre-trigger of unknown
length), `tail_start_from_static` finds the tail from the data instead: the moving-average static
estimate of the sensors' sum (which nulls ``f1``, so the free vibration averages out) is last above
``fraction`` of its peak at the last axle's approach to the far support; the tail starts one filter
span later (half a span for the filter's reach, half a span of margin for the remaining ramp).
The layout rule is exact when its assumptions hold and is the one to use; the detection is a
fallback and a cross-check (the tests check that both agree on synthetic records).

Estimator
---------
1. Decimate the tail by block means of ``q`` samples, ``q`` the largest integer keeping at least
   ``4 * band_hz[1]`` samples per second. A block mean is a linear time-invariant filter, so a
   damped exponential ``exp(s t)`` comes out as ``H(s) exp(s t)``: frequency and damping are kept
   exactly, only amplitude and phase change. Block means of white noise are white (variance
   ``sigma^2 / q``), so little Fisher information on ``f1`` is lost (the gain ``|H|`` at 4.24 Hz
   is 0.988 at 50 Hz), and the fit runs on ~100 samples instead of ~2,000 per sensor. (Block
   sums are computed, ``q`` times the means: every later step is scale-free.)
2. Combine sensors: each sensor's white-noise level is estimated from second differences of the
   first 256 raw samples of its tail (``var(diff2) = 6 sigma^2`` for white noise; a 4 Hz signal
   contributes ``(2 pi f / p)^4`` of its power, nothing); the mean-removed, noise-normalised tails
   are projected on their first principal component (leading eigenvector of the 15 x 15 Gram
   matrix, by four powers of it applied to one of its columns). For a
   single mode seen by all gauges in white noise this is the matched filter (weights
   ``a_i / sigma_i`` after normalisation), the combination with the highest SNR; sensor signs do not
   matter and a dead, noise-only gauge gets a weight near zero.
3. Start: peak of the zero-padded (2x, so a peak between bins loses at most 10 % of its height)
   FFT magnitude inside ``band_hz``, refined by a parabola through the log magnitudes of the peak
   bin and its neighbours (Gaussian interpolation); decay rate ``alpha`` at 2 % of critical. The
   start's error is mostly in ``alpha`` (9-15 standard errors on the synthetic passages), so
   padding 8x instead changes nothing in the fit's iterations (tested on 120 passages) and costs
   1.5x the FFT.
4. Refine: nonlinear least squares of ``y = exp(-alpha t) (a cos w t + b sin w t) + c`` (5
   parameters; ``c`` absorbs the mean removed in step 2 and any gauge offset), time centred on the
   tail's middle for conditioning, by variable projection (Golub and Pereyra 1973, with Kaufman's
   1975 Jacobian): for given ``(alpha, w)`` the three linear parameters are a linear least
   squares, so the search runs over ``(alpha, w)`` alone, Levenberg-Marquardt on the rss left by
   the linear fit. The 6 x 6 Gram matrix of the columns ``cos, sin, 1, y, t cos, t sin`` (one
   complex exponential and one matrix product per trial) holds the linear fit, its rss, the
   Gauss-Newton step and the covariance (`_Projection`); from the FFT start the fit converges in
   2-3 steps (3-4 trials), where the 5-parameter Levenberg-Marquardt with the analytic Jacobian
   this module used before took 3-4 steps of a 5 x 5 solve each, about 4x the time, and
   ``scipy.optimize.least_squares`` on the same model 12x (``bench/bench_f1.py`` prints all
   three; the tests check that scipy finds the same minimum).
   With Gaussian white noise this is the maximum-likelihood estimate, asymptotically efficient
   (the tests check its spread against the Cramér-Rao bound from the Fisher information).
5. ``f1`` is the undamped natural frequency ``sqrt(w^2 + alpha^2) / (2 pi)``, the quantity a modal
   analysis gives (at 3 % damping it is 0.045 % above the damped frequency ``w / (2 pi)``, which is
   reported too); damping ratio ``alpha / sqrt(w^2 + alpha^2)``. Standard errors from the fit's
   covariance ``s^2 (J^T J)^-1`` (its ``(alpha, w)`` block, which variable projection gives
   directly), ``s^2 = RSS / (m - 5)``, propagated to ``f1``. They assume white
   residuals; on real records (other modes, traffic on the approach) they may be optimistic, which
   is why `aggregate_f1` widens its standard error by the observed scatter.

Higher modes: the plate's first torsion (13.72 Hz) lies outside the default band and is nearly
orthogonal to the first mode over a 2 s tail; at equal amplitude it leaves ``f1`` unbiased (tested).
When it dominates the tail the principal component follows it and the passage is usually rejected
(too noisy) rather than mis-estimated. Aliasing: the decimated rate is at least ``4 * band_hz[1]``
and a block mean attenuates, but does not remove, content above its Nyquist frequency; so keep
``band_hz[1]`` at or above half the second mode's frequency (7 Hz here; the default 12 Hz does),
or the torsion folds into the decimated series. Narrowing only ``band_hz[0]`` is always safe.

Quality and rejection
---------------------
The quality measure is the fit's output SNR, ``10 log10(sum(fit_oscillation^2) / s^2)`` dB (the
fitted oscillation's mean removed): the energy of the fitted free vibration over the residual
noise variance, which is what sets the frequency's Cramér-Rao bound (independent of the
decimation). Pure noise gives 5-15 dB, median 10 dB (the largest of ~50 periodogram
ordinates; measured over 1,000 seeds, 1 and 15 sensors), a usable tail 25 dB and more (28-43 dB
on the synthetic passages with 2 % noise). A passage gets no ``f1``, with a reason starting with one of the
``REASON_*`` prefixes, when: the tail is too short to hold ``min_cycles`` cycles at the band's top
(or holds too few samples to start), the SNR is below ``min_snr_db``, the fit does not converge or
leaves the band, the tail holds fewer than ``min_cycles`` cycles of the fitted frequency, or the
damping ratio is not that of a free vibration (outside ``damping_range``). The SNR is checked
before the cycle count, so pure noise is "too noisy" whatever frequency the fit wanders to.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.analysis.static_estimate import filter_span_samples, moving_average_static

__all__ = [
    "DEFAULT_BAND_HZ",
    "DEFAULT_MIN_CYCLES",
    "DEFAULT_MIN_SNR_DB",
    "REASON_FIT_FAILED",
    "REASON_NOT_FREE_VIBRATION",
    "REASON_TAIL_TOO_SHORT",
    "REASON_TOO_NOISY",
    "F1Aggregate",
    "F1Estimate",
    "aggregate_f1",
    "estimate_f1",
    "exit_time_s",
    "tail_start_from_static",
    "tail_start_index",
]

DEFAULT_BAND_HZ = (0.5, 12.0)
"""Search band for the first mode, Hz: short and medium road spans have f1 of 1-10 Hz."""

DEFAULT_MIN_CYCLES = 4.0
"""Fewer cycles of the estimated frequency in the tail: no estimate."""

DEFAULT_MIN_SNR_DB = 20.0
"""Output SNR below this, dB (pure noise gives 5-15 dB, median 10 dB): no estimate."""

DEFAULT_DAMPING_RANGE = (-0.02, 0.2)
"""Damping ratios accepted as a free vibration (slightly negative allowed for noise)."""

DEFAULT_TAIL_MARGIN_S = 0.05
"""Margin after the computed exit time, s (a 2.5 % speed error on a 2 s crossing)."""

REASON_TAIL_TOO_SHORT = "tail too short"
REASON_TOO_NOISY = "too noisy"
REASON_FIT_FAILED = "fit failed"
REASON_NOT_FREE_VIBRATION = "not a free vibration"

_ZERO_PAD = 2
_NOISE_SAMPLES = 256
_MAX_DFT_ENTRIES = 1 << 15
_MIN_DECIMATED_SAMPLES = 12
_MAX_ITERATIONS = 40
_N_PARAMETERS = 5


@dataclass(frozen=True)
class F1Estimate:
    """Result of `estimate_f1` for one passage.

    Attributes
    ----------
    f1_hz : float or None
        Undamped natural frequency of the dominant mode, Hz; None when rejected (see `reason`).
    standard_error_hz : float or None
        Standard error of `f1_hz`, Hz, from the fit's covariance.
    damped_frequency_hz : float or None
        Damped frequency ``w / (2 pi)`` of the fitted oscillation, Hz.
    damping_ratio : float or None
        Damping ratio ``alpha / (2 pi f1)``, dimensionless.
    snr_db : float or None
        Quality: output SNR of the fit, dB (module docstring). Reported also when the passage is
        rejected as too noisy; None when no fit was made.
    n_cycles : float or None
        Cycles of the estimated frequency in the tail used.
    n_samples : int
        Raw samples per sensor in the tail used (after trimming to whole decimation blocks).
    reason : str or None
        Why there is no estimate, starting with a ``REASON_*`` prefix; None when `f1_hz` is set.
    """

    f1_hz: float | None
    standard_error_hz: float | None
    damped_frequency_hz: float | None
    damping_ratio: float | None
    snr_db: float | None
    n_cycles: float | None
    n_samples: int
    reason: str | None


@dataclass(frozen=True)
class F1Aggregate:
    """Result of `aggregate_f1` for one window.

    Attributes
    ----------
    f1_hz : float or None
        Weighted mean of the retained estimates, Hz; None when there are none.
    standard_error_hz : float or None
        Its standard error, Hz (module docstring of `aggregate_f1`).
    count : int
        Estimates retained.
    n_rejected : int
        Estimates left out as outliers (finite ones only; non-finite inputs are dropped silently).
    """

    f1_hz: float | None
    standard_error_hz: float | None
    count: int
    n_rejected: int


def exit_time_s(speed_m_s: float, axle_spacings_m: Sequence[float], span_m: float) -> float:
    """Time from the first axle's arrival on the entry support to the last axle's exit, s.

    Parameters
    ----------
    speed_m_s : float
        Vehicle speed, m/s, positive.
    axle_spacings_m : sequence of float
        Axle spacings front to back, m (empty for a single axle).
    span_m : float
        Span length, m, positive.

    Returns
    -------
    float
        ``(span_m + sum(axle_spacings_m)) / speed_m_s``, s.

    Examples
    --------
    >>> exit_time_s(16.0, [3.6, 6.1, 1.3, 1.3], 20.0)
    2.01875
    """
    if not (math.isfinite(speed_m_s) and speed_m_s > 0):
        raise ValueError(f"speed_m_s must be positive and finite, got {speed_m_s!r}")
    if not (math.isfinite(span_m) and span_m > 0):
        raise ValueError(f"span_m must be positive and finite, got {span_m!r}")
    return (span_m + float(sum(axle_spacings_m))) / speed_m_s


def tail_start_index(
    sampling_rate_hz: float,
    speed_m_s: float,
    axle_spacings_m: Sequence[float],
    span_m: float,
    *,
    margin_s: float = DEFAULT_TAIL_MARGIN_S,
) -> int:
    """First sample of the free-vibration tail, from the vendor's record layout.

    Sample 0 is the first axle's arrival on the entry support (module docstring).

    Parameters
    ----------
    sampling_rate_hz : float
        Sampling rate, Hz.
    speed_m_s : float
        Vehicle speed, m/s.
    axle_spacings_m : sequence of float
        Axle spacings front to back, m.
    span_m : float
        Span length, m.
    margin_s : float, optional
        Time added after the exit, s, for the speed's measurement error.

    Returns
    -------
    int
        ``ceil((t_exit + margin_s) * sampling_rate_hz)``; may exceed the record length (no tail).

    Examples
    --------
    >>> tail_start_index(1000.0, 16.0, [3.6, 6.1, 1.3, 1.3], 20.0)
    2069
    """
    if not (math.isfinite(sampling_rate_hz) and sampling_rate_hz > 0):
        raise ValueError(f"sampling_rate_hz must be positive and finite, got {sampling_rate_hz!r}")
    t_s = exit_time_s(speed_m_s, axle_spacings_m, span_m) + margin_s
    # Round away float noise first (2.06875 s * 1000 is 2068.7500000000005, not above 2068.75).
    return max(0, math.ceil(round(t_s * sampling_rate_hz, 9)))


def tail_start_from_static(
    strain_microstrain: ArrayLike,
    sampling_rate_hz: float,
    f1_hz: float,
    *,
    fraction: float = 0.02,
) -> int:
    """First sample of the free-vibration tail, found from the record (no layout assumed).

    Parameters
    ----------
    strain_microstrain : array_like, shape (n_sensors, n_samples) or (n_samples,)
        Measured strain, microstrain, tension positive.
    sampling_rate_hz : float
        Sampling rate, Hz.
    f1_hz : float
        Nominal first natural frequency, Hz (the bridge's registered value); sets the filter span.
    fraction : float, optional
        Threshold on the static estimate of the sensors' sum, as a fraction of its peak.

    Returns
    -------
    int
        One filter span after the last sample at which the static estimate of the sum exceeds
        `fraction` of its peak (module docstring); ``n_samples`` when that is past the end.

    Examples
    --------
    A triangular hump over 0-2 s, then a decaying 4 Hz ring: the static estimate is last above 2 %
    of its peak 27 ms after the hump ends (the filter's reach), and the tail starts one span (251
    samples) later.

    >>> t = np.arange(4000) / 1000.0
    >>> hump = np.clip(1.0 - np.abs(t - 1.0), 0.0, None)
    >>> ring = 0.05 * np.exp(-0.5 * t) * np.sin(2 * np.pi * 4.0 * t)
    >>> int(tail_start_from_static(hump + ring, 1000.0, 4.0))
    2279
    """
    x = np.atleast_2d(np.asarray(strain_microstrain, dtype=np.float64))
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"strain_microstrain must be (n_sensors, n_samples), got shape {x.shape}")
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must lie in (0, 1), got {fraction!r}")
    n = x.shape[1]
    span = filter_span_samples(sampling_rate_hz, f1_hz)
    # Sum of sensors with their sign: tension-positive gauges under a sagging span add up; the
    # sign of the largest excursion is taken as positive so a compression-only layout works too.
    total = x.sum(axis=0)
    if abs(total.min()) > abs(total.max()):
        total = -total
    static = moving_average_static(total, span)
    peak = float(static.max())
    if not peak > 0:
        return n
    above = np.flatnonzero(static > fraction * peak)
    return int(min(n, above[-1] + 1 + span))


@lru_cache(maxsize=8)
def _ones(q: int, dtype: type[np.floating]) -> NDArray[np.floating]:
    """A read-only vector of `q` ones of `dtype`, for `_decimate`."""
    ones: NDArray[np.floating] = np.ones(q, dtype=dtype)
    ones.flags.writeable = False
    return ones


def _decimate(tail: NDArray[np.floating], q: int) -> NDArray[np.float64]:
    """Block sums of `q` samples along the last axis, float64; `tail` holds whole blocks.

    Sums, not means: every later step is scale-free per sensor, so the factor ``q`` is never
    divided out. A product with a vector of ones (BLAS, the kernels the combination's products
    use; faster than ``sum`` over a short last axis, and than ``einsum`` when the caches are
    cold), in the input's precision (20 float32 terms lose nothing that matters at 1e-7
    relative), then cast.
    """
    blocks = tail.reshape(tail.shape[0], tail.shape[1] // q, q)
    sums = blocks @ _ones(q, np.float32 if tail.dtype == np.float32 else np.float64)
    return sums if sums.dtype == np.float64 else sums.astype(np.float64)


@lru_cache(maxsize=16)
def _row_starts(n_rows: int, row_length: int) -> NDArray[np.intp]:
    """``np.add.reduceat`` indices summing each row's first ``row_length - 2`` second differences
    of `_combine`'s flattened head (even entries; the odd ones mark the two that straddle rows)."""
    starts = np.arange(n_rows) * row_length
    indices = np.column_stack((starts, starts + row_length - 2)).ravel()[:-1]
    indices.flags.writeable = False
    return indices


_SECOND_DIFFERENCE = np.array([1.0, -2.0, 1.0])
_SECOND_DIFFERENCE.flags.writeable = False


def _combine(tail: NDArray[np.floating], decimated: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """First principal component of the noise-normalised, mean-removed decimated tails, (m,).

    Up to a positive factor (the estimator is scale-free); None for a constant tail.

    Raises
    ------
    ValueError
        When the tail holds a NaN or an infinity: it reaches the Gram matrix (or, for one sensor,
        the series' energy), so one scalar check covers the whole tail.
    """
    n, m = decimated.shape
    if n == 1:
        y = decimated[0] - decimated[0].sum() / m
        energy = float(y @ y)
        if not math.isfinite(energy):
            raise ValueError("strain_microstrain holds NaN or infinite samples in the tail")
        return y if energy > 0 else None
    # Noise level from the first _NOISE_SAMPLES of the tail: about 5 % relative error on sigma,
    # plenty for weights (the SNR loss is second order in the weights' error), at an eighth of the
    # cost of the whole tail. Sums of squared second differences (6 sigma^2 per term), on the
    # heads laid end to end: numpy 2.4 runs a 2-D ufunc on row slices through a copying buffer
    # (100 kB allocated for a 30 kB difference; cachegrind counted ~110 kB of memcpy a call).
    length = min(_NOISE_SAMPLES, tail.shape[1])
    head = np.ascontiguousarray(tail[:, :length], dtype=np.float64).ravel()
    d2 = np.correlate(head, _SECOND_DIFFERENCE)
    d2 *= d2
    power = np.add.reduceat(d2, _row_starts(n, length))[::2].tolist()
    # A noise-free channel must not get an infinite weight (a constant one has no signal anyway):
    # sigma floored at 1e-3 of the largest. Fifteen numbers: Python is cheaper than numpy.
    floor = 1e-6 * max(power)
    weight = np.array([1.0 / math.sqrt(p) if p > floor else 1.0 / math.sqrt(floor or 1.0) for p in power])
    z = decimated - (decimated.sum(axis=1) / m)[:, np.newaxis]
    z *= weight[:, np.newaxis]
    # Leading eigenvector of the Gram matrix G by powers of it: G^4 applied to the unit vector of
    # the sensor with the largest normalised energy, three matrix-vector products on G's column
    # (cheaper than eigh, and than squaring G). The error left is (l2 / l1)^4 in the weights;
    # on the synthetic passages with 2 % noise l2 / l1 is 0.035 (median) to 0.27, and the
    # combined energy lost to it is 1e-11 to 1e-5 of the largest eigenvalue (G^9: 2e-11). G is
    # scaled to unit trace first, so that its powers can neither overflow nor underflow.
    gram = z @ z.T
    trace = float(gram.trace())
    if not math.isfinite(trace):
        raise ValueError("strain_microstrain holds NaN or infinite samples in the tail")
    if not trace > 0:
        return None
    gram *= 1.0 / trace
    column = gram[:, int(gram.diagonal().argmax())]
    return (gram @ (gram @ (gram @ column))) @ z


@lru_cache(maxsize=16)
def _centred_times_s(m: int, rate_hz: float) -> NDArray[np.float64]:
    """Times of the `m` decimated samples, s, read-only: block k's sum sits at the middle of its
    block, and time is centred on the tail's middle (conditioning of the fit)."""
    t = np.arange(m, dtype=np.float64)
    t -= 0.5 * (m - 1)
    t /= rate_hz
    t.flags.writeable = False
    return t


@lru_cache(maxsize=8)
def _dft_rows(m: int, nfft: int, first_bin: int, n_bins: int) -> NDArray[np.float64]:
    """``cos`` then ``sin`` rows of the `nfft`-point DFT of `m` samples at `n_bins` bins from
    `first_bin`, shape (2 n_bins, m), read-only."""
    phase = (2.0 * math.pi / nfft) * np.outer(np.arange(first_bin, first_bin + n_bins), np.arange(m))
    rows = np.vstack((np.cos(phase), np.sin(phase)))
    rows.flags.writeable = False
    return rows


def _band_power(y: NDArray[np.float64], nfft: int, first_bin: int, n_bins: int) -> NDArray[np.float64]:
    """``|FFT(y, nfft)|^2`` at bins ``first_bin .. first_bin + n_bins - 1``.

    By one product with the DFT's rows when they are few (a 2 s tail at 50 Hz: 122 x 100), cheaper
    than the FFT right after a decode, whose code is then out of the caches; else by the FFT.
    """
    if 2 * n_bins * y.size > _MAX_DFT_ENTRIES:
        spectrum = np.fft.rfft(y, nfft)[first_bin : first_bin + n_bins]
        return spectrum.real**2 + spectrum.imag**2
    parts = _dft_rows(y.size, nfft, first_bin, n_bins) @ y
    parts *= parts
    return parts[:n_bins] + parts[n_bins:]


def _fft_start(y: NDArray[np.float64], rate_hz: float, band_hz: tuple[float, float]) -> float | None:
    """Frequency of the largest zero-padded FFT magnitude inside the band, interpolated, Hz.

    `y` has its mean removed already (`_combine`). Powers, not magnitudes: the log parabola's
    shift is the same (a factor 2 in the logs cancels).
    """
    m = y.size
    nfft = 1 << max(math.ceil(math.log2(_ZERO_PAD * m)), 4)
    df = rate_hz / nfft
    lo = max(1, math.ceil(band_hz[0] / df))
    hi = min(nfft // 2 - 1, math.floor(band_hz[1] / df))
    if hi < lo:
        return None
    # Bins lo - 1 .. hi + 1: the band and one neighbour on each side for the parabola.
    power = _band_power(y, nfft, lo - 1, hi - lo + 3)
    k = 1 + int(power[1:-1].argmax())
    left, centre, right = (math.log(v + 1e-300) for v in power[k - 1 : k + 2].tolist())
    curvature = left - 2.0 * centre + right
    shift = 0.5 * (left - right) / curvature if curvature < 0 else 0.0
    return (lo - 1 + k + min(0.5, max(-0.5, shift))) * df


class _Fit(NamedTuple):
    """`_fit_damped_sinusoid`'s result (see there)."""

    alpha_per_s: float
    omega_rad_s: float
    rss: float
    oscillation_energy: float
    covariance: tuple[float, float, float]
    status: str


class _Projection:
    """The damped-sinusoid problem at one ``(alpha, w)``, from the Gram matrix of its columns.

    Columns, in order: ``cos, sin, 1, y, t cos, t sin`` (``cos`` standing for
    ``exp(-alpha t) cos(w t)``, time centred). With ``R`` the Cholesky factor of the Gram
    matrix's linear block (the first three columns) and ``R[:3, 3:]`` its rows for the others:

    * the linear parameters are the least squares of ``y`` on the first three columns,
      ``R[:3, :3] (a, b, c) = R[:3, 3]``;
    * the Schur complement ``H = G[3:, 3:] - R[:3, 3:]^T R[:3, 3:]`` is the Gram matrix of the
      last three columns with the first three projected out: the rss ``H[0, 0]``, the ``t``
      columns against the residual ``g = H[0, 1:]``, and their own Gram matrix ``S = H[1:, 1:]``;
    * the fitted oscillation ``a cos + b sin`` has coordinates ``u = (a R00 + b R01, b R11)``
      on the first two orthonormal columns, the constant ``(R02, R12, R22)`` (norm ``sqrt(m)``)
      on the first three: so with its mean removed its energy is
      ``|u|^2 - (u0 R02 + u1 R12)^2 / m``.

    The rss by difference (``y . y`` less the part the linear columns explain) is exact to about
    1e-16 of ``y . y``: for a noise-free record it is rounding noise, which the stopping rule
    allows for (and it is floored at zero).

    Moving ``s = -alpha + i w`` by ``ds`` changes the model, to first order, by
    ``Re(A ds t exp(s t))``, ``A = a - i b``: the ``t`` columns with coefficients
    ``z = (Re(A ds), -Im(A ds))``. So the Gauss-Newton step (Kaufman's, the linear parameters
    re-solved at every point) is ``z = S^-1 g``, ``ds = (z0 - i z1) / A``, and ``g^T S^-1 g``
    is the decrease of the rss it predicts. ``S / sigma^2`` is the Fisher information of ``z``
    with the linear parameters eliminated, whence the covariance of ``(alpha, w)``: the same
    as the corresponding block of the 5-parameter ``sigma^2 (J^T J)^-1``.
    """

    __slots__ = ("a", "b", "det", "energy", "g0", "g1", "oscillation_energy", "rss", "s00", "s01", "s11")

    def __init__(self, gram: list[list[float]]) -> None:
        (g00, g01, g02, g03, g04, g05), (_, g11, g12, g13, g14, g15), (*_, g22, g23, g24, g25) = gram[:3]
        g33, g34, g35 = gram[3][3:]
        g44, g45, g55 = gram[4][4], gram[4][5], gram[5][5]
        # Cholesky factor of the linear columns' block, then their rows for columns 3-5.
        r00 = math.sqrt(g00)
        r01, r02 = g01 / r00, g02 / r00
        r11 = math.sqrt(g11 - r01 * r01)
        r12 = (g12 - r01 * r02) / r11
        r22 = math.sqrt(g22 - r02 * r02 - r12 * r12)
        r03, r04, r05 = g03 / r00, g04 / r00, g05 / r00
        r13, r14, r15 = (g13 - r01 * r03) / r11, (g14 - r01 * r04) / r11, (g15 - r01 * r05) / r11
        r23 = (g23 - r02 * r03 - r12 * r13) / r22
        r24 = (g24 - r02 * r04 - r12 * r14) / r22
        r25 = (g25 - r02 * r05 - r12 * r15) / r22
        # What is left of columns 3-5 with the linear ones projected out (Schur complement): the
        # rss, the t columns against the residual (g), and their Gram (S).
        self.rss = max(g33 - r03 * r03 - r13 * r13 - r23 * r23, 0.0)
        self.energy = g33
        self.g0 = g34 - r03 * r04 - r13 * r14 - r23 * r24
        self.g1 = g35 - r03 * r05 - r13 * r15 - r23 * r25
        self.s00 = g44 - r04 * r04 - r14 * r14 - r24 * r24
        self.s01 = g45 - r04 * r05 - r14 * r15 - r24 * r25
        self.s11 = g55 - r05 * r05 - r15 * r15 - r25 * r25
        self.det = self.s00 * self.s11 - self.s01 * self.s01
        c = r23 / r22
        b = (r13 - r12 * c) / r11
        a = (r03 - r01 * b - r02 * c) / r00
        self.a, self.b = a, b
        u0, u1 = a * r00 + b * r01, b * r11
        self.oscillation_energy = u0 * u0 + u1 * u1 - (u0 * r02 + u1 * r12) ** 2 / g22

    def decrease(self) -> float:
        """``g^T S^-1 g``: the rss decrease a Gauss-Newton step predicts."""
        g0, g1 = self.g0, self.g1
        return (self.s11 * g0 * g0 - 2.0 * self.s01 * g0 * g1 + self.s00 * g1 * g1) / self.det

    def step(self, lam: float) -> tuple[float, float]:
        """``(d alpha, d w)`` of the step damped by Marquardt's ``lam`` (0: Gauss-Newton)."""
        d00, d11 = self.s00 * (1.0 + lam), self.s11 * (1.0 + lam)
        det = d00 * d11 - self.s01 * self.s01
        z0 = (d11 * self.g0 - self.s01 * self.g1) / det
        z1 = (d00 * self.g1 - self.s01 * self.g0) / det
        a, b = self.a, self.b
        amplitude2 = a * a + b * b
        return -(a * z0 + b * z1) / amplitude2, (b * z0 - a * z1) / amplitude2

    def covariance(self) -> tuple[float, float, float]:
        """``(var alpha, cov, var w)`` divided by ``sigma^2``: ``K^-1 S^-1 K^-T``."""
        a, b = self.a, self.b
        amplitude2 = a * a + b * b
        # K^-1 = [[-a, -b], [b, -a]] / |A|^2 maps z to (d alpha, d w).
        u0, u1, v0, v1 = -a / amplitude2, -b / amplitude2, b / amplitude2, -a / amplitude2
        p00, p01, p11 = self.s11 / self.det, -self.s01 / self.det, self.s00 / self.det
        return (
            u0 * u0 * p00 + 2.0 * u0 * u1 * p01 + u1 * u1 * p11,
            u0 * v0 * p00 + (u0 * v1 + u1 * v0) * p01 + u1 * v1 * p11,
            v0 * v0 * p00 + 2.0 * v0 * v1 * p01 + v1 * v1 * p11,
        )

    def usable(self) -> bool:
        """A finite problem with a non-zero amplitude and a non-singular ``S``."""
        return math.isfinite(self.det) and self.det > 0 and self.a * self.a + self.b * self.b > 0


def _fit_damped_sinusoid(
    y: NDArray[np.float64], t: NDArray[np.float64], omega0: float, alpha0: float
) -> _Fit:
    """Variable-projection fit of ``y = exp(-alpha t) (a cos w t + b sin w t) + c`` at times `t`.

    Levenberg-Marquardt over the two nonlinear parameters ``(alpha, w)``; at every trial the three
    linear ones are the least squares solution for it (Golub-Pereyra variable projection with
    Kaufman's Jacobian, `_Projection`), so each trial is one complex exponential and one Gram
    matrix of the m x 6 matrix of columns, and the rest is arithmetic in Python on its entries. Stops
    when the Gauss-Newton step would lower the rss by under 1e-4 s^2 (a step under 0.01
    standard errors; what is left after it is smaller again, by the convergence rate), at the
    point that was evaluated: its rss, oscillation and covariance are the ones reported.

    Returns
    -------
    _Fit
        ``status`` is "converged", "not converged", or "singular" (no amplitude, or a singular
        Fisher information, at the point reached).
    """
    m = y.size
    # Complex columns (exp(s t), 1 + i y, t exp(s t)) viewed as the real m x 6 matrix of columns
    # cos, sin, 1, y, t cos, t sin (its Gram matrix is one matrix product).
    work = np.empty((m, 3), dtype=np.complex128)
    work[:, 1].real = 1.0
    work[:, 1].imag = y
    columns = work.view(np.float64)
    phasor, t_phasor = work[:, 0], work[:, 2]
    # Complex times: a complex-by-real product casts the real operand on every call.
    t_complex = t.astype(np.complex128)
    exponent = np.empty(m, dtype=np.complex128)
    # exp(-alpha t) overflows past 709: a trial that far out is rejected unevaluated.
    t_max = max(abs(float(t[0])), abs(float(t[-1])))

    def project(alpha: float, omega: float) -> _Projection | None:
        if abs(alpha) * t_max > 700.0:
            return None
        np.multiply(t_complex, complex(-alpha, omega), out=exponent)
        np.exp(exponent, out=phasor)
        np.multiply(phasor, t_complex, out=t_phasor)
        try:
            return _Projection((columns.T @ columns).tolist())
        except (ValueError, ZeroDivisionError):  # cos, sin, 1 dependent (w = 0): no sqrt
            return None

    def result(alpha: float, omega: float, at: _Projection, status: str) -> _Fit:
        covariance = at.covariance() if status != "singular" else (math.nan,) * 3
        return _Fit(alpha, omega, at.rss, at.oscillation_energy, covariance, status)

    alpha, omega = alpha0, omega0
    current = project(alpha, omega)
    if current is None or not current.usable():
        return _Fit(alpha, omega, math.nan, math.nan, (math.nan,) * 3, "singular")
    dof = m - _N_PARAMETERS
    lam = 1e-6
    for _ in range(_MAX_ITERATIONS):
        # The floor at rounding level of the data's energy lets a noise-free record stop.
        if current.decrease() <= 1e-4 * current.rss / dof + 1e-24 * current.energy:
            return result(alpha, omega, current, "converged")
        d_alpha, d_omega = current.step(lam)
        trial = project(alpha + d_alpha, omega + d_omega)
        if trial is not None and trial.rss < current.rss and trial.usable():
            alpha, omega, current = alpha + d_alpha, omega + d_omega, trial
            lam = max(lam * 0.1, 1e-9)
        else:
            lam = 1e-3 if lam < 1e-3 else lam * 10.0
            if lam > 1e8:
                # No downhill step at any damping: a (local) minimum to working precision.
                return result(alpha, omega, current, "converged")
    return result(alpha, omega, current, "not converged")


def _rejected(
    reason: str, n_samples: int, snr_db: float | None = None, n_cycles: float | None = None
) -> F1Estimate:
    return F1Estimate(None, None, None, None, snr_db, n_cycles, n_samples, reason)


def estimate_f1(
    strain_microstrain: ArrayLike,
    sampling_rate_hz: float,
    tail_start_index: int,
    *,
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    min_cycles: float = DEFAULT_MIN_CYCLES,
    min_snr_db: float = DEFAULT_MIN_SNR_DB,
    damping_range: tuple[float, float] = DEFAULT_DAMPING_RANGE,
) -> F1Estimate:
    """First natural frequency of one passage from its free-vibration tail.

    Parameters
    ----------
    strain_microstrain : array_like, shape (n_sensors, n_samples) or (n_samples,)
        Measured strain, microstrain (any unit: the estimate is scale-free), float32 or float64,
        finite; time on the last axis.
    sampling_rate_hz : float
        Sampling rate, Hz.
    tail_start_index : int
        First sample of the free vibration (`tail_start_index` or `tail_start_from_static`); the
        tail runs from there to the end of the record.
    band_hz : (float, float), optional
        Frequency band searched for the mode, Hz. The worker can narrow it around the bridge's
        registered f1 (e.g. +-30 %) to stay clear of the torsion mode.
    min_cycles : float, optional
        Fewest cycles of the estimated frequency the tail must hold.
    min_snr_db : float, optional
        Lowest accepted output SNR, dB (module docstring).
    damping_range : (float, float), optional
        Accepted damping ratios.

    Returns
    -------
    F1Estimate
        ``f1_hz`` None with a `reason` when the passage is rejected.

    Raises
    ------
    ValueError
        On a record that is not 1-D or 2-D, holds non-finite samples in the tail used, or on bad
        scalars.

    Examples
    --------
    A 4.24 Hz mode with 3 % damping, seen by two gauges for 2 s after the exit at 1 kHz:

    >>> rate_hz, f_hz, zeta = 1000.0, 4.24, 0.03
    >>> t = np.arange(2000) / rate_hz
    >>> w = 2 * np.pi * f_hz
    >>> ring = np.exp(-zeta * w * t) * np.cos(w * np.sqrt(1 - zeta**2) * t)
    >>> noise = np.random.default_rng(0).normal(0.0, 0.05, (2, t.size))
    >>> result = estimate_f1(np.vstack((ring, 0.5 * ring)) + noise, rate_hz, 0)
    >>> round(result.f1_hz, 2), round(result.damping_ratio, 2), result.reason
    (4.24, 0.03, None)
    >>> result.standard_error_hz < 0.005
    True

    A record that ends at the exit has no tail:

    >>> estimate_f1(np.vstack((ring, ring)), rate_hz, 1900).reason
    'tail too short: 100 samples at 1000 Hz, fewer than 12 decimated samples'
    """
    x = np.asarray(strain_microstrain)
    if x.ndim == 1:
        x = x[np.newaxis, :]
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"strain_microstrain must be (n_sensors, n_samples), got shape {x.shape}")
    if not (math.isfinite(sampling_rate_hz) and sampling_rate_hz > 0):
        raise ValueError(f"sampling_rate_hz must be positive and finite, got {sampling_rate_hz!r}")
    low_hz, high_hz = band_hz
    if not (0 < low_hz < high_hz):
        raise ValueError(f"band_hz must be 0 < low < high, got {band_hz!r}")
    start = int(tail_start_index)
    if start < 0:
        raise ValueError(f"tail_start_index must be non-negative, got {tail_start_index!r}")
    tail = x[:, start:]

    q = max(1, int(sampling_rate_hz // (4.0 * high_hz)))
    rate_hz = sampling_rate_hz / q
    m = tail.shape[1] // q
    n_used = m * q
    if m < _MIN_DECIMATED_SAMPLES:
        return _rejected(
            f"{REASON_TAIL_TOO_SHORT}: {tail.shape[1]} samples at {sampling_rate_hz:g} Hz, "
            f"fewer than {_MIN_DECIMATED_SAMPLES} decimated samples",
            tail.shape[1],
        )
    tail = tail[:, :n_used]
    decimated = _decimate(tail, q)
    y = _combine(tail, decimated)
    if y is None:
        return _rejected(f"{REASON_TOO_NOISY}: the tail is constant, no oscillation", n_used)
    duration_s = n_used / sampling_rate_hz

    if high_hz * duration_s < min_cycles:
        return _rejected(
            f"{REASON_TAIL_TOO_SHORT}: {duration_s:.3g} s holds fewer than {min_cycles:g} cycles "
            f"of any frequency in the band",
            n_used,
        )
    start_hz = _fft_start(y, rate_hz, (low_hz, min(high_hz, 0.5 * rate_hz)))
    if start_hz is None:
        return _rejected(f"{REASON_TAIL_TOO_SHORT}: no frequency resolution in the band", n_used)

    t = _centred_times_s(m, rate_hz)
    omega0 = 2.0 * math.pi * start_hz
    fit = _fit_damped_sinusoid(y, t, omega0, 0.02 * omega0)
    if fit.status == "singular":
        return _rejected(f"{REASON_FIT_FAILED}: singular Fisher information at the start", n_used)
    alpha = fit.alpha_per_s
    # (a, b, w) and (a, -b, -w) are the same model: take the positive frequency.
    omega = abs(fit.omega_rad_s)
    s2 = fit.rss / (m - _N_PARAMETERS)
    if not math.isfinite(s2):
        return _rejected(f"{REASON_FIT_FAILED}: the fit diverged", n_used)
    # Mean removed (`_Projection`): a fit wandering to a fraction of a cycle can trade a huge
    # slow oscillation against the offset, an "energy" that explains nothing.
    oscillation_energy = fit.oscillation_energy
    snr_db = 10.0 * math.log10(max(oscillation_energy, 1e-300) / s2) if s2 > 0 else math.inf
    damped_hz = omega / (2.0 * math.pi)
    n_cycles = damped_hz * duration_s
    if snr_db < min_snr_db:
        return _rejected(
            f"{REASON_TOO_NOISY}: SNR {snr_db:.1f} dB below {min_snr_db:g} dB", n_used, snr_db, n_cycles
        )
    if fit.status != "converged":
        return _rejected(
            f"{REASON_FIT_FAILED}: the damped-sinusoid fit did not converge", n_used, snr_db, n_cycles
        )
    if not (low_hz <= damped_hz <= high_hz):
        return _rejected(
            f"{REASON_FIT_FAILED}: fitted {damped_hz:.3g} Hz outside the band {low_hz:g}-{high_hz:g} Hz",
            n_used,
            snr_db,
            n_cycles,
        )
    if n_cycles < min_cycles:
        return _rejected(
            f"{REASON_TAIL_TOO_SHORT}: {n_cycles:.1f} cycles of {damped_hz:.3g} Hz, fewer than {min_cycles:g}",
            n_used,
            snr_db,
            n_cycles,
        )
    omega_n = math.hypot(omega, alpha)
    zeta = alpha / omega_n
    if not (damping_range[0] <= zeta <= damping_range[1]):
        return _rejected(
            f"{REASON_NOT_FREE_VIBRATION}: damping ratio {zeta:.3g} outside "
            f"{damping_range[0]:g}..{damping_range[1]:g}",
            n_used,
            snr_db,
            n_cycles,
        )
    # f1 = hypot(w, alpha) / 2 pi: gradient (alpha, w) / (2 pi omega_n) over (alpha, w).
    # With the fitted sign of w (the covariance is of the fitted parameters).
    g_alpha, g_omega = alpha / (2.0 * math.pi * omega_n), fit.omega_rad_s / (2.0 * math.pi * omega_n)
    var_alpha, cov_alpha_omega, var_omega = fit.covariance
    variance = s2 * (
        g_alpha * g_alpha * var_alpha
        + 2.0 * g_alpha * g_omega * cov_alpha_omega
        + g_omega * g_omega * var_omega
    )
    return F1Estimate(
        f1_hz=omega_n / (2.0 * math.pi),
        standard_error_hz=math.sqrt(max(variance, 0.0)),
        damped_frequency_hz=damped_hz,
        damping_ratio=zeta,
        snr_db=snr_db,
        n_cycles=n_cycles,
        n_samples=n_used,
        reason=None,
    )


def aggregate_f1(
    values_hz: ArrayLike,
    standard_errors_hz: ArrayLike,
    *,
    rejection_sigmas: float = 5.0,
) -> F1Aggregate:
    """Robust window aggregate of per-passage f1 estimates.

    Outliers are rejected against the median: an estimate is left out when
    ``|f_i - median| > rejection_sigmas * max(1.4826 MAD, se_i)`` (the MAD scale is the spread a
    Gaussian sample would have; a passage's own standard error floors it so that agreeing estimates
    with a tiny MAD are not rejected). The retained ones are averaged with inverse-variance weights
    ``w_i = 1 / se_i^2``. Standard error: ``1 / sqrt(sum w_i)`` times the Birge ratio
    ``sqrt(chi2 / (n - 1))`` when that exceeds 1, so that a scatter larger than the per-passage
    standard errors claim (temperature drift over a day, optimistic fits) widens it instead of being
    hidden.

    Parameters
    ----------
    values_hz : array_like, shape (n,)
        Per-passage f1, Hz; None or NaN entries (passages without an estimate) are dropped.
    standard_errors_hz : array_like, shape (n,)
        Their standard errors, Hz; entries that are not positive and finite are dropped.
    rejection_sigmas : float, optional
        Rejection threshold in robust standard deviations.

    Returns
    -------
    F1Aggregate

    Examples
    --------
    >>> result = aggregate_f1([4.240, 4.242, 4.238, 4.241, 3.1], [0.002, 0.002, 0.002, 0.002, 0.002])
    >>> round(result.f1_hz, 4), round(result.standard_error_hz, 4), result.count, result.n_rejected
    (4.2402, 0.001, 4, 1)
    """
    values = np.asarray(values_hz, dtype=np.float64).ravel()
    errors = np.asarray(standard_errors_hz, dtype=np.float64).ravel()
    if values.shape != errors.shape:
        raise ValueError(
            f"values_hz and standard_errors_hz differ in shape: {values.shape} vs {errors.shape}"
        )
    if not (math.isfinite(rejection_sigmas) and rejection_sigmas > 0):
        raise ValueError(f"rejection_sigmas must be positive and finite, got {rejection_sigmas!r}")
    usable = np.isfinite(values) & np.isfinite(errors) & (errors > 0)
    values, errors = values[usable], errors[usable]
    if values.size == 0:
        return F1Aggregate(None, None, 0, 0)
    median = float(np.median(values))
    robust_sd = 1.4826 * float(np.median(np.abs(values - median)))
    keep = np.abs(values - median) <= rejection_sigmas * np.maximum(robust_sd, errors)
    kept, kept_errors = values[keep], errors[keep]
    weights = 1.0 / kept_errors**2
    total_weight = float(weights.sum())
    mean = float(weights @ kept) / total_weight
    standard_error = 1.0 / math.sqrt(total_weight)
    if kept.size > 1:
        birge = math.sqrt(float(weights @ (kept - mean) ** 2) / (kept.size - 1))
        standard_error *= max(1.0, birge)
    return F1Aggregate(mean, standard_error, int(kept.size), int(values.size - kept.size))
