"""Dynamic Amplification Factor (DAF) per sensor, paper section 3.

``DAF_i = max_t total_i(t) / max_t static_i(t)``. Sign convention: tension positive, so a sagging
span (sensors on the soffit) gives positive strain and the maxima are the tension peaks.

A DAF exists only where the static peak is clearly positive. When ``max static_i`` is at most
``min_static_fraction`` times the largest static magnitude anywhere in the passage (all sensors,
all samples), or at most ``min_static_microstrain``, the sensor's DAF is NaN: a sensor in
compression only, a dead or disconnected gauge, or one that the vehicle barely loads would give a
ratio of noise to noise. The passage-wide reference (rather than the sensor's own peak) is what
lets a flat, noise-only channel be recognised.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DEFAULT_MIN_STATIC_FRACTION", "DEFAULT_MIN_STATIC_MICROSTRAIN", "dynamic_amplification"]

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
    valid = peak_static > threshold
    daf[valid] = peak_total[valid] / peak_static[valid]
    return daf
