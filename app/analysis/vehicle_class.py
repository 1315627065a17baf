"""Vehicle class from the axle spacing pattern (DESIGN "Processing a passage", step 5).

Axles closer than ``group_gap_m`` belong to one group (a tandem or tridem); the class is the list of
group sizes from the front, joined by "+". The paper's 5-axle tractor-semitrailer, spacings
3.6, 6.1, 1.3, 1.3 m, is "1+1+3"; a two-axle rigid truck is "1+1". A DAF pattern is specific to
the vehicle, so baselines are built per class.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["DEFAULT_GROUP_GAP_M", "vehicle_class"]

DEFAULT_GROUP_GAP_M = 2.0
"""A spacing strictly over 2.0 m starts a new axle group."""


def vehicle_class(axle_spacings_m: Sequence[float], group_gap_m: float = DEFAULT_GROUP_GAP_M) -> str:
    """Axle-group pattern of a vehicle, e.g. "1+1+3".

    Parameters
    ----------
    axle_spacings_m : sequence of float
        Distances between consecutive axles, front to back, m; one fewer than the axles. Empty
        for a single axle.
    group_gap_m : float, optional
        A spacing strictly greater than this splits two groups, m.

    Returns
    -------
    str
        Group sizes from the front joined by "+"; "1" for a single axle.

    Raises
    ------
    ValueError
        On a non-positive or non-finite spacing or gap.
    """
    if not (math.isfinite(group_gap_m) and group_gap_m > 0):
        raise ValueError(f"group_gap_m must be positive and finite, got {group_gap_m!r}")
    sizes = [1]
    for spacing in axle_spacings_m:
        if not (math.isfinite(spacing) and spacing > 0):
            raise ValueError(f"axle spacings must be positive and finite, got {spacing!r}")
        if spacing > group_gap_m:
            sizes.append(1)
        else:
            sizes[-1] += 1
    return "+".join(str(size) for size in sizes)
