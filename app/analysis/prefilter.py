"""Optional zero-phase low-pass of the strain before the DAF peak is taken (issue 8, item 3).

Why. White strain noise adds its own peak to the measured maximum: with 2 % noise (of the
passage's peak) on 1 kHz samples the largest of the many samples near the strain peak sits a few
noise standard deviations above the clean peak, so every DAF gains a bias (issue 8 measured
+0.04) and its scatter grows; docs/detection.md shows what filtering does to detection. The dynamic part of a passage lives below ~15 Hz (the deck's first modes and
the axle-hop frequencies of the trucks), so a low-pass well above that removes most of the noise
and leaves the signal.

How. A Butterworth low-pass of order ``order`` applied forward and backward
(:func:`scipy.signal.sosfiltfilt`): the phase cancels (zero phase: a peak stays where it was) and
the magnitude is squared. The digital Butterworth (bilinear transform, pre-warped at the
cut-off) has ``|H(f)|**2 = 1 / (1 + (tan(pi f / fs) / tan(pi fc / fs))**(2 order))``, the
analogue ``1 / (1 + (f / fc)**(2 order))`` with the frequency axis warped; the forward-backward
gain is that ``|H|**2``. The cut-off is a
per-bridge setting, stored with the bridge and applied identically to baseline and windows, so
that reprocessing after a change of the cut-off is exact. ``cutoff_hz=None`` is no filter (the
paper's unfiltered DAF, which ``shm-sim reproduce`` keeps).

Edges: ``sosfiltfilt`` pads with an odd extension of ``3 * n_taps`` samples (scipy's default
``padlen`` for a second-order-sections filter, 15 for order 4); a record not longer than that is
returned unfiltered (:func:`min_samples_to_filter`); `app.analysis.passage.analyse_passage`
refuses such a record instead, so that a bridge's DAFs all come from filtered records.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike, NDArray

__all__ = ["DEFAULT_ORDER", "butterworth_gain", "lowpass_zero_phase", "min_samples_to_filter"]

DEFAULT_ORDER = 4
"""Butterworth order of each pass (the forward-backward filter has twice this roll-off)."""


def min_samples_to_filter(order: int = DEFAULT_ORDER) -> int:
    """Shortest record :func:`lowpass_zero_phase` filters (a shorter one it returns unchanged).

    ``sosfiltfilt``'s default odd padding is ``3 * n_taps`` samples and needs a record longer than
    that; a Butterworth of order ``n`` has ``ceil(n / 2)`` sections, ``n_taps = 2 * sections + 1``,
    less one for an odd order (its first-order section has a zero third coefficient).

    Examples
    --------
    >>> min_samples_to_filter(4)
    16
    """
    return 3 * (2 * math.ceil(order / 2) + 1 - order % 2) + 1


def butterworth_gain(
    frequency_hz: ArrayLike, cutoff_hz: float, sampling_rate_hz: float, order: int = DEFAULT_ORDER
) -> NDArray[np.float64]:
    """Gain of the forward-backward digital Butterworth filter (module docstring).

    Parameters
    ----------
    frequency_hz : array_like
        Frequencies, Hz.
    cutoff_hz : float
        Cut-off (half-power point of one pass), Hz.
    sampling_rate_hz : float
        Sampling rate, Hz.
    order : int
        Order of one pass.

    Returns
    -------
    ndarray
        Gain of :func:`lowpass_zero_phase` (the square of one pass's magnitude); 0.5 at ``fc``.

    Examples
    --------
    >>> float(butterworth_gain(20.0, 20.0, 1000.0))
    0.5
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    ratio = np.tan(np.pi * f / sampling_rate_hz) / np.tan(np.pi * cutoff_hz / sampling_rate_hz)
    return 1.0 / (1.0 + ratio ** (2 * order))


def lowpass_zero_phase(
    strain: ArrayLike, sampling_rate_hz: float, cutoff_hz: float | None, order: int = DEFAULT_ORDER
) -> NDArray[np.float64]:
    """Zero-phase Butterworth low-pass along the last axis.

    Parameters
    ----------
    strain : array_like, shape (..., n_samples)
        Strain, any unit (microstrain in the service); time on the last axis.
    sampling_rate_hz : float
        Sampling rate, Hz.
    cutoff_hz : float or None
        Cut-off, Hz, below the Nyquist frequency; None returns the record unchanged (as float64).
    order : int
        Butterworth order of one pass, >= 1.

    Returns
    -------
    ndarray, same shape, float64

    Raises
    ------
    ValueError
        On a cut-off outside ``(0, sampling_rate_hz / 2)`` or an order below 1.

    Examples
    --------
    A constant passes unchanged (gain 1 at 0 Hz):

    >>> out = lowpass_zero_phase(np.full((2, 500), 3.0), 1000.0, 20.0)
    >>> bool(np.allclose(out, 3.0))
    True
    """
    x = np.asarray(strain, dtype=np.float64)
    if cutoff_hz is None:
        return x.copy()
    if not (math.isfinite(sampling_rate_hz) and sampling_rate_hz > 0):
        raise ValueError(f"sampling_rate_hz must be positive, got {sampling_rate_hz!r}")
    if not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < 0.5 * sampling_rate_hz):
        raise ValueError(f"cutoff_hz must be in (0, {0.5 * sampling_rate_hz:g}) Hz, got {cutoff_hz!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    if x.shape[-1] < min_samples_to_filter(int(order)):
        return x.copy()
    sos, zi = _design(float(cutoff_hz), float(sampling_rate_hz), int(order))
    return _sosfiltfilt(sos, zi, x)


def _sosfiltfilt(
    sos: NDArray[np.float64], zi: NDArray[np.float64], x: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``scipy.signal.sosfiltfilt(sos, x, axis=-1)``, bit for bit, with the initial state cached.

    Why not scipy's: it rebuilds ``sosfilt_zi(sos)`` (a linear solve per section) and
    re-validates its arguments on every call; with ``zi`` computed once per design the same
    steps cost 0.39 instead of 0.51 ms CPU per 15 x 2,000 record, nearly all of it the two
    ``sosfilt`` passes (0.16 ms each; `bench/bench_prefilter.py`, load 6.4-6.2 on 2 cores).
    The result is a view of the last pass's output (reversed, extension cut off), not a copy.
    A test checks that the output equals scipy's exactly.
    Steps as scipy's: odd extension by ``edge`` samples, forward pass started from the
    steady state of the first sample, backward pass likewise, extension cut off.
    """
    n_taps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    edge = 3 * n_taps
    ext = np.concatenate(
        [2.0 * x[..., :1] - x[..., edge:0:-1], x, 2.0 * x[..., -1:] - x[..., -2 : -edge - 2 : -1]], axis=-1
    )
    state = zi.reshape((sos.shape[0],) + (1,) * (x.ndim - 1) + (2,))
    y, _ = scipy.signal.sosfilt(sos, ext, axis=-1, zi=state * ext[..., :1])
    y, _ = scipy.signal.sosfilt(sos, y[..., ::-1], axis=-1, zi=state * y[..., -1:])
    return np.asarray(y[..., ::-1][..., edge:-edge], dtype=np.float64)  # a view: no copy


_MAX_DESIGNS = 256
_SOS_CACHE: dict[tuple[float, float, int], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}


def _design(
    cutoff_hz: float, sampling_rate_hz: float, order: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Second-order sections and their unit-step steady state, once per (cut-off, rate, order).

    The worker sees one or a few (cut-off, rate) pairs per bridge; the rate comes from the
    vendor, so a cache past `_MAX_DESIGNS` entries is emptied rather than left to grow.
    """
    key = (cutoff_hz, sampling_rate_hz, order)
    if key not in _SOS_CACHE:
        if len(_SOS_CACHE) >= _MAX_DESIGNS:
            _SOS_CACHE.clear()
        sos = np.asarray(
            scipy.signal.butter(order, cutoff_hz, btype="low", fs=sampling_rate_hz, output="sos")
        )
        _SOS_CACHE[key] = (sos, np.asarray(scipy.signal.sosfilt_zi(sos), dtype=np.float64))
    return _SOS_CACHE[key]
