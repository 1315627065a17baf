"""Static strain estimate by a centred moving-average filter (MAF), paper section 3.

The measured (total) strain is static plus dynamic. The static part is approximated by a centred
moving average over one first natural period ``T1 = 1 / f1`` of the bridge: a span of ``p * T1``
samples (``p`` = sampling rate) averages a sinusoid at ``f1`` to zero, so the first mode drops out.

Ends: the record is extended on both sides by odd (point-antisymmetric) padding, the padded value at
index ``-k`` being ``2 * x[0] - x[k]`` and at ``n - 1 + k`` being ``2 * x[n-1] - x[n-1-k]``. A
window centred on the first sample then averages pairs that sum to ``2 * x[0]``, so the filtered
record starts exactly at ``x[0]`` (zero when the first axle is on the first support), and a straight
line is left unchanged everywhere, ends included.

Span longer than the record: the padding is applied repeatedly (reflect about ``x[0]``, then about
``x[n-1]``, and so on). The extension is then a periodic signal of period ``2 (n - 1)`` plus the
straight line through ``x[0]`` and ``x[n-1]``, which keeps both end properties above and keeps the
filter exactly the requested ``p * T1`` average, rather than silently shortening the span (which
would stop the filter from nulling ``f1``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["filter_span_samples", "moving_average_static"]


def filter_span_samples(sampling_rate_hz: float, f1_hz: float) -> int:
    """Number of samples in one first natural period, rounded to the nearest odd integer.

    Parameters
    ----------
    sampling_rate_hz : float
        Sampling rate ``p`` of the strain record, Hz. Positive and finite.
    f1_hz : float
        First natural frequency of the bridge, Hz. Positive and finite.

    Returns
    -------
    int
        Odd span ``>= 1``. ``p / f1`` lies between two odd integers; the nearer one is taken.
        Tie rule: when ``p / f1`` is exactly an even integer (equidistant from two odd ones) the
        larger odd count is taken, so the window never covers less than one full period.
        Example: 1000 Hz and 4.24 Hz give 235.85 samples, hence 235.

    Raises
    ------
    ValueError
        If either argument is not positive and finite.
    """
    for name, value in (("sampling_rate_hz", sampling_rate_hz), ("f1_hz", f1_hz)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    samples_per_period = sampling_rate_hz / f1_hz
    # Odd numbers are 2k + 1; the nearest one has k = round((v - 1) / 2), ties (v even) rounded up.
    k = math.floor((samples_per_period - 1.0) / 2.0 + 0.5)
    return max(1, 2 * k + 1)


def _odd_extension(x: NDArray[np.floating], half_span: int) -> NDArray[np.float64]:
    """Odd-padded copy of `x`, float64, preceded by one zero column (the running sums' origin).

    Parameters
    ----------
    x : ndarray, shape (..., n_samples), n_samples >= 2
    half_span : int
        ``(span - 1) / 2``, >= 0.

    Returns
    -------
    ndarray, shape (..., 1 + n_samples + 2 * half_span), float64
        Column 0 is zero; columns ``1 .. 2 * half_span + n_samples`` hold the extended record,
        extended index ``t`` (from ``-half_span``) at column ``t + half_span + 1``.
    """
    n = x.shape[-1]
    h = half_span
    if h <= n - 1:
        # Common case: one reflection at each end. Filled in place into one buffer because at
        # 15 x 2,000 samples fresh temporaries (page faults) cost more than the arithmetic.
        buf = np.empty(x.shape[:-1] + (n + 2 * h + 1,), dtype=np.float64)
        buf[..., 0] = 0.0
        buf[..., h + 1 : h + 1 + n] = x
        if h:
            first = buf[..., h + 1 : h + 2]
            last = buf[..., h + n : h + n + 1]
            # Column h + 1 + k holds x[k]: left pad columns 1..h take 2 x[0] - x[h..1],
            # right pad columns n+h+1..n+2h take 2 x[n-1] - x[n-2..n-1-h].
            np.subtract(2.0 * first, buf[..., 2 * h + 1 : h + 1 : -1], out=buf[..., 1 : h + 1])
            np.subtract(2.0 * last, buf[..., h + n - 1 : n - 1 : -1], out=buf[..., h + 1 + n :])
        return buf
    # Span longer than the record: repeated point reflection. Extended index t maps to
    # r = t mod P (P = 2 (n - 1)) in the base period plus q = floor(t / P) times the rise
    # 2 (x[n-1] - x[0]) over one period.
    x64 = np.asarray(x, dtype=np.float64)
    first = x64[..., :1]
    last = x64[..., -1:]
    period = 2 * (n - 1)
    t = np.arange(-h, n + h)
    q, r = np.divmod(t, period)
    mirrored = r > n - 1
    source = np.where(mirrored, period - r, r)
    extended = np.where(mirrored, 2.0 * last - x64[..., source], x64[..., source]) + q * (
        2.0 * (last - first)
    )
    buf = np.zeros(x.shape[:-1] + (n + 2 * h + 1,), dtype=np.float64)
    buf[..., 1:] = extended
    return buf


def moving_average_static(strain: ArrayLike, span_samples: int) -> NDArray[np.float64]:
    """Centred moving average with odd padding at both ends: the static strain estimate.

    Parameters
    ----------
    strain : array_like, shape (n_sensors, n_samples) or (n_samples,)
        Total strain, any unit (microstrain in the service); time on the last axis.
        float32 or float64; accumulated in float64.
    span_samples : int
        Odd number of samples averaged, centred on each sample (see `filter_span_samples`).
        May exceed the record length (see the module docstring for the rule).

    Returns
    -------
    ndarray, same shape as `strain`, float64
        Filtered strain. Element ``[..., 0]`` equals ``strain[..., 0]`` and a linear record is
        returned unchanged.

    Raises
    ------
    ValueError
        If `span_samples` is not a positive odd integer or the record is empty.
    """
    span = int(span_samples)
    if span != span_samples or span < 1 or span % 2 == 0:
        raise ValueError(f"span_samples must be a positive odd integer, got {span_samples!r}")
    x = np.asarray(strain)
    if x.ndim == 0 or x.shape[-1] == 0:
        raise ValueError("strain must have at least one sample on its last axis")
    n = x.shape[-1]
    if span == 1 or n == 1:
        # A one-sample window, or a single sample whose odd extension is constant.
        return x.astype(np.float64, copy=True)
    # Running sums in place: window sum = c[i + span] - c[i], one pass, O(n), float64.
    csum = _odd_extension(x, (span - 1) // 2)
    np.cumsum(csum, axis=-1, out=csum)
    static = np.subtract(csum[..., span:], csum[..., :-span])
    static /= span
    return static
