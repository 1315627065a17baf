"""Temperature bins of the damage score: a (velocity bin, temperature bin) cell as one integer.

The deck's stiffness follows its temperature, and the DAF-speed pattern moves with it by more
than a small crack moves it (docs/detection.md, 'Temperature'). A bridge registered with
``temperature_bin_width_c`` therefore splits each of the score's (sensor, velocity bin) cells by
the passage's deck temperature, ``floor(temperature_c / width)``, and compares a window with its
baseline only in the cells both hold, each standardised by its own baseline sd
(`app.analysis.damage_score`, ``per_cell_sd``). The score's code takes any integer cell key,
so the pair travels as one: ``velocity_bin * TEMPERATURE_KEY_SPAN + temperature_bin + offset``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["TEMPERATURE_KEY_SPAN", "cell_keys", "cell_statistics", "temperature_bins"]

#: Temperature bins a velocity bin's key leaves room for (centred on 0 degC): at the narrowest
#: width the API takes (0.5 degC) that is +-1,024 degC, well past any deck.
TEMPERATURE_KEY_SPAN = 4096


def temperature_bins(temperature_c: ArrayLike, width_c: float) -> NDArray[np.int64]:
    """Each temperature's bin, ``floor(temperature_c / width_c)`` (bins start at multiples of
    the width, so 0 degC opens one).

    >>> temperature_bins([-0.1, 0.0, 1.9, 2.0], 2.0).tolist()
    [-1, 0, 0, 1]
    """
    if width_c <= 0:
        raise ValueError("width_c must be positive")
    return np.floor(np.asarray(temperature_c, dtype=np.float64) / width_c).astype(np.int64)


def cell_keys(velocity_bin: ArrayLike, temperature_bin: ArrayLike) -> NDArray[np.int64]:
    """One integer per (velocity bin, temperature bin), distinct for distinct pairs.

    >>> cell_keys([0, 0, 1], [-1, 0, -1]).tolist()
    [2047, 2048, 6143]
    """
    t = np.asarray(temperature_bin, dtype=np.int64)
    half = TEMPERATURE_KEY_SPAN // 2
    if t.size and int(np.abs(t).max()) >= half:
        raise ValueError(f"temperature bins must lie within +-{half - 1}")
    return np.asarray(velocity_bin, dtype=np.int64) * TEMPERATURE_KEY_SPAN + t + half


def cell_statistics(
    daf: ArrayLike, cell_key: ArrayLike
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Count, mean and sample sd (ddof=1; NaN below 2) of each (sensor column, cell) of a DAF
    matrix (passages x sensors, NaN left out).

    Returns ``(sensor_column, cell_key, count, mean, std)``, one entry per non-empty cell.

    >>> s, k, n, m, sd = cell_statistics([[1.0, np.nan], [3.0, 2.0]], [5, 5])
    >>> s.tolist(), k.tolist(), n.tolist(), m.tolist(), sd.round(4).tolist()
    ([0, 1], [5, 5], [2, 1], [2.0, 2.0], [1.4142, nan])
    """
    values = np.asarray(daf, dtype=np.float64)
    keys = np.asarray(cell_key, dtype=np.int64)
    finite = np.isfinite(values)
    column = np.broadcast_to(np.arange(values.shape[1])[None, :], values.shape)[finite]
    key = np.broadcast_to(keys[:, None], values.shape)[finite]
    x = values[finite]
    pairs, cell = np.unique(np.stack([column, key], axis=1), axis=0, return_inverse=True)
    cell = cell.reshape(-1)
    count = np.bincount(cell, minlength=len(pairs))
    total = np.bincount(cell, weights=x, minlength=len(pairs))
    mean = total / count
    squares = np.bincount(cell, weights=(x - mean[cell]) ** 2, minlength=len(pairs))
    with np.errstate(invalid="ignore", divide="ignore"):
        std = np.where(count >= 2, np.sqrt(squares / (count - 1)), np.nan)
    return pairs[:, 0], pairs[:, 1], count, mean, std
