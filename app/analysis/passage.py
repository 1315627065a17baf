"""One passage from raw strain to DAF, velocity bin and vehicle class (DESIGN steps 2-5).

Validation of the physical ranges (step 1) belongs to the API schemas; this module only checks what
it needs to compute (shapes, finiteness, positive rates).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.analysis.binning import velocity_bin
from app.analysis.daf import dynamic_amplification, no_daf_reasons
from app.analysis.prefilter import lowpass_zero_phase, min_samples_to_filter
from app.analysis.static_estimate import filter_span_samples, moving_average_static
from app.analysis.vehicle_class import DEFAULT_GROUP_GAP_M, vehicle_class

__all__ = ["PassageAnalysis", "analyse_passage"]


@dataclass(frozen=True)
class PassageAnalysis:
    """Result of `analyse_passage`.

    Attributes
    ----------
    daf : ndarray, shape (n_sensors,), float64
        DAF per sensor in the row order of the input; NaN where undefined (see `app.analysis.daf`).
    velocity_bin : int
        Velocity bin index, ``floor(speed / bin width)``.
    vehicle_class : str
        Axle-group pattern, e.g. "1+1+3".
    filter_span_samples : int
        Odd moving-average span used, samples.
    no_daf_reasons : tuple of (str or None), one per sensor
        Why a sensor has no DAF (`app.analysis.daf.no_daf_reasons`); None where it has one.
    """

    daf: NDArray[np.float64]
    velocity_bin: int
    vehicle_class: str
    filter_span_samples: int
    no_daf_reasons: tuple[str | None, ...] = ()


def analyse_passage(
    strain_microstrain: ArrayLike,
    sampling_rate_hz: float,
    f1_hz: float,
    speed_m_s: float,
    velocity_bin_width_m_s: float,
    axle_spacings_m: Sequence[float],
    *,
    group_gap_m: float = DEFAULT_GROUP_GAP_M,
    prefilter_cutoff_hz: float | None = None,
) -> PassageAnalysis:
    """Static estimate, DAF per sensor, velocity bin and vehicle class of one passage.

    Parameters
    ----------
    strain_microstrain : array_like, shape (n_sensors, n_samples)
        Measured strain, microstrain, tension positive, float32 or float64; finite.
    sampling_rate_hz : float
        Sampling rate, Hz.
    f1_hz : float
        The bridge's first natural frequency, Hz; sets the filter span ``p / f1``.
    speed_m_s : float
        Vehicle speed, m/s.
    velocity_bin_width_m_s : float
        Width of the velocity bins, m/s.
    axle_spacings_m : sequence of float
        Axle spacings front to back, m.
    group_gap_m : float, optional
        Spacing above which axles form separate groups, m.
    prefilter_cutoff_hz : float or None, optional
        The bridge's pre-filter cut-off, Hz: a zero-phase Butterworth low-pass
        (`app.analysis.prefilter.lowpass_zero_phase`) of the record before the static estimate and
        the peak, so both come from the same filtered record (as the detection study measures).
        None (the default, and the paper's method) is no filter.

    Returns
    -------
    PassageAnalysis

    Raises
    ------
    ValueError
        On a record that is not 2-D, is empty, holds non-finite samples or is shorter than the
        filter span, or on bad scalars; on a cut-off at or above the Nyquist frequency or a
        record too short to filter.
    """
    strain = np.asarray(strain_microstrain)
    if strain.ndim != 2 or strain.shape[0] == 0 or strain.shape[1] == 0:
        raise ValueError(f"strain_microstrain must be (n_sensors, n_samples), got shape {strain.shape}")
    if not np.isfinite(strain).all():
        raise ValueError("strain_microstrain holds NaN or infinite samples")
    if not (math.isfinite(speed_m_s) and speed_m_s > 0):
        raise ValueError(f"speed_m_s must be positive and finite, got {speed_m_s!r}")
    span = filter_span_samples(sampling_rate_hz, f1_hz)
    if span > strain.shape[1]:
        # A record shorter than one natural period has no meaningful static estimate,
        # and the padding it would need grows with p / f1, not with the record.
        raise ValueError(
            f"record of {strain.shape[1]} samples is shorter than the filter span of {span} samples "
            f"(one natural period at {f1_hz:g} Hz and {sampling_rate_hz:g} Hz sampling)"
        )
    # Judged on the record as sent: a filter leaves rounding noise (~1e-12) on a constant row.
    constant = np.ptp(strain, axis=1) == 0
    if prefilter_cutoff_hz is not None:
        if not prefilter_cutoff_hz > f1_hz:
            # Registration and PATCH check this once f1 is known; a bridge that estimated its f1
            # after its cut-off was set is caught here, before the response is filtered away.
            raise ValueError(
                f"the bridge's pre-filter cut-off of {prefilter_cutoff_hz:g} Hz is not above its f1 of "
                f"{f1_hz:g} Hz: it would remove the dynamic response; change prefilter_cutoff_hz"
            )
        if not sampling_rate_hz > 2.0 * prefilter_cutoff_hz:
            raise ValueError(
                f"{sampling_rate_hz:g} Hz sampling (Nyquist {sampling_rate_hz / 2:g} Hz) cannot honour "
                f"the bridge's pre-filter cut-off of {prefilter_cutoff_hz:g} Hz"
            )
        if strain.shape[1] < min_samples_to_filter():
            # lowpass_zero_phase would hand such a record back unfiltered; refuse it instead,
            # so that every DAF of a bridge with a cut-off comes from a filtered record.
            raise ValueError(
                f"record of {strain.shape[1]} samples is too short for the pre-filter "
                f"(needs at least {min_samples_to_filter()})"
            )
        strain = lowpass_zero_phase(strain, sampling_rate_hz, prefilter_cutoff_hz)
    static = moving_average_static(strain, span)
    daf = dynamic_amplification(strain, static, constant=constant)
    # Reasons only where a DAF is missing: the usual passage pays nothing for them.
    reasons = no_daf_reasons(strain, static, constant=constant) if np.isnan(daf).any() else [None] * len(daf)
    return PassageAnalysis(
        daf=daf,
        velocity_bin=velocity_bin(speed_m_s, velocity_bin_width_m_s),
        vehicle_class=vehicle_class(axle_spacings_m, group_gap_m),
        filter_span_samples=span,
        no_daf_reasons=tuple(reasons),
    )
