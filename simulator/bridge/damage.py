"""Crack damage as a local loss of bending stiffness (section 2.2 of the paper).

A crack at the bottom of the deck is modelled, after Sinha et al., as a loss of
stiffness over a longitudinal strip of three times the deck depth (3 m). The
model multiplies the whole constitutive matrix (``Dx, D1, Dy, Dxy``) of the
plate by a factor ``1 - loss(x, y)`` at every Gauss point; the mass is unchanged.

Extents (transverse), for a deck ``0 <= y <= width``:

- ``full_through``: the whole width;
- ``part_through_1``: the loaded half, ``0 <= y <= width / 2`` (the truck runs
  centred at ``y = 2.25 m`` on the 9 m deck);
- ``part_through_2``: the other half, ``width / 2 <= y <= width``.

Shapes (longitudinal), centred at ``centre_x_m`` with half length ``h = length_m / 2``:

- ``triangular``: ``loss = loss_fraction * max(0, 1 - |x - centre| / h)``, the
  paper's text (peak in the central elements, healthy at 1.5 m);
- ``uniform``: ``loss = loss_fraction`` for ``|x - centre| <= h``.

Which reproduces Table 2
------------------------
Measured with this package's 3078-DOF plate (healthy f1 = 4.2416 Hz), relative
change of f1 in %, paper's Table 2 in brackets:

=============================  ==============  ===============  ===============
loss, shape and position        full_through   part_through_1   part_through_2
=============================  ==============  ===============  ===============
10 %, uniform at 8.0 m           -1.44 (-1.41)    -0.71 (-0.70)    -0.71 (-0.70)
30 %, uniform at 8.0 m           -5.24 (-5.23)    -2.46 (-2.35)    -2.46 (-2.35)
10 %, triangular at 10.0 m       -0.85            -0.42            -0.42
30 %, triangular at 10.0 m       -2.74            -1.31            -1.31
10 %, triangular at 8.0 m        -0.74            -0.37            -0.37
30 %, triangular at 8.0 m        -2.38            -1.13            -1.13
=============================  ==============  ===============  ===============

A triangular loss removes half the stiffness-length of a uniform one and is
largest where the curvature of the first mode is largest (midspan), so midspan
is its best position, and even there 30 % full-through gives only -2.7 %
against the paper's -5.2 %: the triangular shape as described cannot produce
Table 2. A uniform loss centred 8.0 m from the entry support does (to 0.03
percentage points for full-through; part-through is about 0.1 point larger
than the paper at 30 %). The default reproduction therefore uses
``shape="uniform"``, ``centre_x_m=8.0`` (see ``/work/shared/DESIGN.md``).
The two part-through extents give the same f1 change because the first mode
is symmetric about the deck centre line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Extent = Literal["full_through", "part_through_1", "part_through_2"]
Shape = Literal["triangular", "uniform"]

EXTENTS: tuple[str, ...] = ("full_through", "part_through_1", "part_through_2")
SHAPES: tuple[str, ...] = ("triangular", "uniform")


@dataclass(frozen=True)
class Damage:
    """A stiffness loss over a strip of the deck.

    Parameters
    ----------
    loss_fraction : float
        Peak stiffness loss, ``0 <= loss_fraction < 1`` (0.3 = 30 %).
    extent : {"full_through", "part_through_1", "part_through_2"}
        Transverse extent (see module docstring).
    centre_x_m : float
        Longitudinal centre of the strip, m from the entry support. Default 8.0,
        the position that reproduces Table 2.
    length_m : float
        Longitudinal length of the strip, m (three deck depths: 3.0).
    shape : {"uniform", "triangular"}
        Longitudinal variation of the loss.
    """

    loss_fraction: float
    extent: Extent = "full_through"
    centre_x_m: float = 8.0
    length_m: float = 3.0
    shape: Shape = "uniform"

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_fraction < 1.0:
            raise ValueError(f"loss_fraction must be in [0, 1), got {self.loss_fraction}")
        if self.extent not in EXTENTS:
            raise ValueError(f"extent must be one of {EXTENTS}, got {self.extent!r}")
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {self.shape!r}")
        if not self.length_m > 0.0:
            raise ValueError(f"length_m must be positive, got {self.length_m}")


def stiffness_factor(
    damage: Damage | None, x_m: np.ndarray, y_m: np.ndarray, width_m: float
) -> np.ndarray:
    """Factor ``1 - loss`` that multiplies the bending stiffness at points.

    Parameters
    ----------
    damage : Damage or None
        The damage; ``None`` is the healthy bridge (factor 1 everywhere).
    x_m, y_m : ndarray, same shape
        Point coordinates (Gauss points), m.
    width_m : float
        Deck width, m; sets the halves of the part-through extents. For a beam
        (``width_m = 0``) every extent is taken as the whole section.

    Returns
    -------
    ndarray, same shape as ``x_m``
        Stiffness factor, dimensionless, in ``(0, 1]``.
    """
    x_m = np.asarray(x_m, dtype=float)
    y_m = np.asarray(y_m, dtype=float)
    if damage is None or damage.loss_fraction == 0.0:
        return np.ones_like(x_m)
    half_length_m = 0.5 * damage.length_m
    distance_m = np.abs(x_m - damage.centre_x_m)
    if damage.shape == "uniform":
        # Tolerance so that a strip edge lying on an element edge is inside.
        longitudinal = (distance_m <= half_length_m * (1.0 + 1e-12)).astype(float)
    else:
        longitudinal = np.clip(1.0 - distance_m / half_length_m, 0.0, 1.0)
    transverse = _transverse_mask(damage.extent, y_m, width_m)
    return 1.0 - damage.loss_fraction * longitudinal * transverse


def _transverse_mask(extent: str, y_m: np.ndarray, width_m: float) -> np.ndarray:
    """1 where the extent covers ``y``, else 0 (shape of ``y_m``)."""
    if extent == "full_through" or width_m <= 0.0:
        return np.ones_like(y_m)
    half_m = 0.5 * width_m
    if extent == "part_through_1":
        return (y_m <= half_m).astype(float)
    return (y_m >= half_m).astype(float)
