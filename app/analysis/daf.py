"""Dynamic Amplification Factor (DAF) per sensor, paper section 3.

``DAF_i = max_t total_i(t) / max_t static_i(t)``. Sign convention: tension positive, so a sagging
span (sensors on the soffit) gives positive strain and the maxima are the tension peaks.

A DAF exists only where the static peak is clearly positive. When ``max static_i`` is at most
``min_static_fraction`` times the largest static magnitude anywhere in the passage (all sensors,
all samples), or at most ``min_static_microstrain``, the sensor's DAF is NaN: a sensor in
compression only, a dead or disconnected gauge, or one that the vehicle barely loads would give a
ratio of noise to noise. The passage-wide reference (rather than the sensor's own peak) is what
lets a flat, noise-only channel be recognised. A constant trace (a gauge stuck at an offset) has
no DAF either. `no_daf_reasons` says which of these applies to each sensor without one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_MIN_STATIC_FRACTION",
    "DEFAULT_MIN_STATIC_MICROSTRAIN",
    "REASON_CONSTANT",
    "REASON_NO_TENSION",
    "REASON_SMALL_STATIC",
    "dynamic_amplification",
    "no_daf_reasons",
]

DEFAULT_MIN_STATIC_FRACTION = 0.05
"""Static peak below 5 % of the passage's largest static magnitude: no DAF."""

DEFAULT_MIN_STATIC_MICROSTRAIN = 1e-3
"""Absolute floor on the static peak, microstrain (far below any gauge's resolution)."""


def dynamic_amplification(
    total: ArrayLike,
    static: ArrayLike,
    *,
    min_static_fraction: float = DEFAULT_MIN_STATIC_FRACTION,
    min_static_microstrain: float = DEFAULT_MIN_STATIC_MICROSTRAIN,
    constant: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """DAF of each sensor: maximum total strain over maximum static strain.

    Parameters
    ----------
    total : array_like, shape (n_sensors, n_samples) or (n_samples,)
        Measured strain, microstrain, tension positive; time on the last axis.
    static : array_like, same shape as `total`
        Static strain (exact, or the moving-average estimate), microstrain.
    min_static_fraction : float, optional
        Relative threshold on ``max static_i`` against the passage's largest ``|static|``.
    min_static_microstrain : float, optional
        Absolute threshold on ``max static_i``, microstrain.
    constant : array_like of bool, shape (n_sensors,), optional
        Which traces are constant (no DAF). Default: judged on `total`; a caller that filtered
        the record passes the mask of the record as sent, since a filter leaves rounding noise
        (~1e-12) on a constant trace.

    Returns
    -------
    ndarray, shape (n_sensors,), float64
        DAF per sensor (shape (1,) for 1-D input); NaN where the static peak is not clearly
        positive (see the module docstring) or the record holds a NaN.

    Raises
    ------
    ValueError
        If the shapes differ or the record is empty.
    """
    total_2d = np.atleast_2d(np.asarray(total))
    static_2d = np.atleast_2d(np.asarray(static))
    if total_2d.shape != static_2d.shape:
        raise ValueError(f"total {total_2d.shape} and static {static_2d.shape} differ in shape")
    if total_2d.shape[-1] == 0:
        raise ValueError("records must have at least one sample")
    peak_total = total_2d.max(axis=-1).astype(np.float64)
    peak_static = static_2d.max(axis=-1).astype(np.float64)
    reference = float(np.max(np.abs(static_2d))) if static_2d.size else 0.0
    threshold = max(min_static_fraction * reference, min_static_microstrain)
    daf = np.full(peak_static.shape, np.nan)
    # A constant trace (a gauge stuck at an offset) has a "static peak" and no response at all.
    valid = (peak_static > threshold) & ~_constant_rows(total_2d, constant)
    daf[valid] = peak_total[valid] / peak_static[valid]
    return daf


def _constant_rows(total_2d: NDArray[np.floating], constant: ArrayLike | None) -> NDArray[np.bool_]:
    if constant is None:
        return np.ptp(total_2d, axis=-1) == 0
    return np.asarray(constant, dtype=bool).reshape(total_2d.shape[:-1])


REASON_CONSTANT = "constant trace: no strain recorded, a dead or disconnected gauge?"
REASON_NO_TENSION = "no tension peak: the static strain is compression only; strain is tension positive"
REASON_SMALL_STATIC = "static peak under {percent:g} % of the passage's largest static strain: barely loaded"


def no_daf_reasons(
    total: ArrayLike,
    static: ArrayLike,
    *,
    min_static_fraction: float = DEFAULT_MIN_STATIC_FRACTION,
    min_static_microstrain: float = DEFAULT_MIN_STATIC_MICROSTRAIN,
    constant: ArrayLike | None = None,
) -> list[str | None]:
    """Why each sensor of `dynamic_amplification` has no DAF (None where it has one).

    The same thresholds as `dynamic_amplification`, read in the order an engineer checks a
    channel: a constant trace (nothing recorded); a static peak under the threshold while the
    static compression exceeds it (the sensor is in compression only, or the vendor's sign is
    reversed); otherwise a static response under the threshold either way (a sensor that the
    vehicle barely loads, or noise only).

    Parameters
    ----------
    total, static, min_static_fraction, min_static_microstrain, constant
        As `dynamic_amplification`.

    Returns
    -------
    list of (str or None), one per sensor

    Examples
    --------
    >>> total = np.array([[0.0, 1.0, 3.0, 1.0], [0.0, -1.0, -3.0, -1.0], [2.0, 2.0, 2.0, 2.0]])
    >>> static = np.array([[0.0, 1.0, 2.0, 1.0], [0.0, -1.0, -2.0, -1.0], [2.0, 2.0, 2.0, 2.0]])
    >>> [reason and reason.split(":")[0] for reason in no_daf_reasons(total, static)]
    [None, 'no tension peak', 'constant trace']
    """
    total_2d = np.atleast_2d(np.asarray(total, dtype=np.float64))
    static_2d = np.atleast_2d(np.asarray(static, dtype=np.float64))
    defined = np.isfinite(
        dynamic_amplification(
            total_2d,
            static_2d,
            min_static_fraction=min_static_fraction,
            min_static_microstrain=min_static_microstrain,
            constant=constant,
        )
    )
    reference = float(np.max(np.abs(static_2d))) if static_2d.size else 0.0
    threshold = max(min_static_fraction * reference, min_static_microstrain)
    flat_rows = _constant_rows(total_2d, constant)
    no_tension = -static_2d.min(axis=-1) > threshold
    small = REASON_SMALL_STATIC.format(percent=100 * min_static_fraction)
    return [
        None if ok else REASON_CONSTANT if flat else REASON_NO_TENSION if negative else small
        for ok, flat, negative in zip(defined, flat_rows, no_tension, strict=True)
    ]
