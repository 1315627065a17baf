"""Velocity bins of the DAF-velocity pattern (paper section 4: 0.3 m/s = 1.08 km/h steps).

Bin ``k`` holds speeds in ``[k * width, (k + 1) * width)``. A speed that sits on a bin edge in
decimal arithmetic is often just below it in binary floating point: 31 * 0.3 evaluates to
9.299999999999999 and 9.299999999999999 / 0.3 to 30.999999999999996; 7.56 km/h / 3.6 gives
2.0999999999999996 m/s; 0.3 / 0.1 gives 2.9999999999999996. Plain flooring would put such a speed
one bin low. So a quotient within a relative ``1e-9`` of an integer is taken as that integer before
flooring; 1e-9 of a bin is far below any speed a WIM system resolves (0.1 km/h).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["bin_bounds_m_s", "velocity_bin", "velocity_bins"]

_RELATIVE_SNAP = 1e-9


def _check_width(bin_width_m_s: float) -> None:
    if not (math.isfinite(bin_width_m_s) and bin_width_m_s > 0):
        raise ValueError(f"bin_width_m_s must be positive and finite, got {bin_width_m_s!r}")


def velocity_bin(speed_m_s: float, bin_width_m_s: float) -> int:
    """Index of the velocity bin holding `speed_m_s`: ``floor(speed / width)``, float-safe.

    Parameters
    ----------
    speed_m_s : float
        Vehicle speed, m/s, finite and >= 0.
    bin_width_m_s : float
        Bin width, m/s, positive.

    Returns
    -------
    int
        Bin index ``k >= 0`` with ``k * width <= speed < (k + 1) * width`` (edges snapped, see the
        module docstring).

    Raises
    ------
    ValueError
        On a negative or non-finite speed or a non-positive width.
    """
    _check_width(bin_width_m_s)
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0):
        raise ValueError(f"speed_m_s must be finite and >= 0, got {speed_m_s!r}")
    quotient = speed_m_s / bin_width_m_s
    nearest = round(quotient)
    if abs(quotient - nearest) <= _RELATIVE_SNAP * max(1.0, abs(quotient)):
        return int(nearest)
    return math.floor(quotient)


def velocity_bins(speeds_m_s: ArrayLike, bin_width_m_s: float) -> NDArray[np.int64]:
    """Vectorised `velocity_bin` over an array of speeds.

    Parameters
    ----------
    speeds_m_s : array_like, shape (n,)
        Speeds, m/s, finite and >= 0.
    bin_width_m_s : float
        Bin width, m/s.

    Returns
    -------
    ndarray, shape (n,), int64
    """
    _check_width(bin_width_m_s)
    speeds = np.asarray(speeds_m_s, dtype=np.float64)
    if not np.all(np.isfinite(speeds)) or np.any(speeds < 0):
        raise ValueError("speeds_m_s must be finite and >= 0")
    quotient = speeds / bin_width_m_s
    nearest = np.round(quotient)
    snap = np.abs(quotient - nearest) <= _RELATIVE_SNAP * np.maximum(1.0, np.abs(quotient))
    return np.where(snap, nearest, np.floor(quotient)).astype(np.int64)


def bin_bounds_m_s(bin_index: int, bin_width_m_s: float) -> tuple[float, float]:
    """Speed interval ``[lo, hi)`` of a bin, m/s.

    Parameters
    ----------
    bin_index : int
        Bin index, >= 0.
    bin_width_m_s : float
        Bin width, m/s.

    Returns
    -------
    tuple of float
        ``(bin_index * width, (bin_index + 1) * width)``.
    """
    _check_width(bin_width_m_s)
    if int(bin_index) != bin_index or bin_index < 0:
        raise ValueError(f"bin_index must be an integer >= 0, got {bin_index!r}")
    return (bin_index * bin_width_m_s, (bin_index + 1) * bin_width_m_s)
