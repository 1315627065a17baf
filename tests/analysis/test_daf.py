"""DAF against closed-form records: a moving constant force plus a damped sinusoid at f1."""

import math

import numpy as np
import pytest

from app.analysis.daf import dynamic_amplification
from app.analysis.static_estimate import filter_span_samples, moving_average_static
from tests.synthetic import (
    F1_HZ,
    GAUGE_TO_NEUTRAL_AXIS_M,
    SECOND_MOMENT_M4,
    SPAN_M,
    YOUNG_MODULUS_PA,
    Sensor,
    damped_sinusoid,
    static_strain_microstrain,
)

RATE_HZ = 1000.0
SPEED_M_S = 10.0
WEIGHT_KN = 100.0
ZETA = 0.03
MIDSPAN = Sensor("B3", SPAN_M / 2, 2.25, "B")  # on the wheel path: lateral factor 1


def single_axle_record(relative_amplitude: float):
    """One axle at 10 m/s over the midspan gauge; the dynamic part peaks when the load is there.

    Static: a triangle in time, peak S = W L / 4 * c / (E I) at t_peak = (L/2) / v = 1.0 s
    (sample 1000). Dynamic: a exp(-zeta w t) sin(w_d t + phi), phi chosen so that the sine is 1
    at t_peak, hence max total = S + a exp(-zeta w t_peak): the earlier crests meet a static part
    at most 0.77 S, which with a = 0.1 S stays below that.
    """
    t = np.arange(3001) / RATE_HZ  # 0 .. 3 s: the axle is on the span from 0 to 2 s
    static = static_strain_microstrain(t, SPEED_M_S, [WEIGHT_KN], [], [MIDSPAN])[0]
    peak_static = (
        WEIGHT_KN * 1e3 * SPAN_M / 4 * GAUGE_TO_NEUTRAL_AXIS_M / (YOUNG_MODULUS_PA * SECOND_MOMENT_M4) * 1e6
    )
    t_peak = (SPAN_M / 2) / SPEED_M_S
    omega = 2 * math.pi * F1_HZ
    omega_d = omega * math.sqrt(1 - ZETA**2)
    phase = math.pi / 2 - omega_d * t_peak
    amplitude = relative_amplitude * peak_static
    total = static + amplitude * damped_sinusoid(t, F1_HZ, ZETA, phase)
    expected_daf = 1.0 + relative_amplitude * math.exp(-ZETA * omega * t_peak)
    return t, static, total, peak_static, expected_daf


def test_generator_static_peak_is_the_closed_form():
    _, static, _, peak_static, _ = single_axle_record(0.1)
    assert static.max() == pytest.approx(peak_static, rel=1e-12)
    assert np.argmax(static) == 1000


def test_exact_static_recovers_the_closed_form_daf():
    _, static, total, _, expected_daf = single_axle_record(0.1)
    daf = dynamic_amplification(total[np.newaxis], static[np.newaxis])
    assert daf.shape == (1,)
    assert daf[0] == pytest.approx(expected_daf, rel=1e-12)


def test_moving_average_estimate_is_close_and_biased_high_as_the_paper_says():
    # The MAF flattens the triangular static peak: averaging S (1 - |k| / 1000) over k = -117..117
    # gives S (1 - 117 * 118 / 235000) = 0.941251 S, so DAF_MAF ~ DAF_exact / 0.941251 (section 3:
    # the filtered static is underestimated and the DAF overestimated). The dynamic part's
    # residual after one-period averaging is of order a * zeta * w * T / (2 pi): under 0.1 %.
    _, _, total, _, expected_daf = single_axle_record(0.1)
    span = filter_span_samples(RATE_HZ, F1_HZ)
    assert span == 235
    static_estimate = moving_average_static(total, span)
    daf = dynamic_amplification(total, static_estimate)[0]
    flattening = 1 - 117 * 118 / 235000
    assert daf == pytest.approx(expected_daf / flattening, rel=1e-3)
    assert daf > expected_daf


def test_healthy_oscillation_free_record_has_daf_near_one_with_exact_static():
    _, static, _, _, _ = single_axle_record(0.0)
    assert dynamic_amplification(static, static)[0] == 1.0


def test_compression_only_and_dead_sensors_have_no_daf():
    _, static, total, _, expected_daf = single_axle_record(0.1)
    rng = np.random.default_rng(3)
    totals = np.stack([total, -total, np.zeros_like(total), rng.normal(0, 1e-3, total.shape)])
    statics = np.stack([static, -static, np.zeros_like(static), rng.normal(0, 1e-3, static.shape)])
    daf = dynamic_amplification(totals, statics)
    assert daf[0] == pytest.approx(expected_daf, rel=1e-12)
    assert np.isnan(daf[1:]).all()


def test_relative_threshold_is_five_percent_of_the_passage_peak():
    static = np.array([[0.0, 100.0, 0.0], [0.0, 4.9, 0.0], [0.0, 5.1, 0.0]])
    total = static * 1.1
    daf = dynamic_amplification(total, static)
    assert np.isnan(daf[1])
    np.testing.assert_allclose(daf[[0, 2]], [1.1, 1.1], rtol=1e-12)


def test_all_zero_passage_has_no_daf_anywhere():
    zeros = np.zeros((3, 10))
    assert np.isnan(dynamic_amplification(zeros, zeros)).all()


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError):
        dynamic_amplification(np.zeros((2, 10)), np.zeros((2, 11)))


def test_each_missing_daf_gets_its_reason_by_hand_computed_records() -> None:
    """Four 5-sample sensors, static = total (span 1): the thresholds read by hand.

    Largest |static| in the passage: 10 (sensor 0), so the relative threshold is 0.5 microstrain.
    0: peak 10 -> DAF 1; 1: all zero -> constant; 2: peaks at 0, else negative -> no tension;
    3: peak 0.4 < 0.5 -> too small. A constant trace stuck at 7 has a "static peak" of 7 but no
    DAF (it was 1.0 before: a stuck gauge counted as a perfectly static response).
    """
    from app.analysis.daf import REASON_CONSTANT, REASON_NO_TENSION, no_daf_reasons

    total = np.array(
        [
            [0.0, 5.0, 10.0, 5.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, -5.0, -10.0, -5.0, 0.0],
            [0.0, 0.2, 0.4, 0.2, 0.0],
            [7.0, 7.0, 7.0, 7.0, 7.0],
        ]
    )
    daf = dynamic_amplification(total, total)
    assert daf[0] == 1.0 and np.isnan(daf[1:]).all()
    reasons = no_daf_reasons(total, total)
    assert reasons[:3] == [None, REASON_CONSTANT, REASON_NO_TENSION]
    assert reasons[3] is not None and "under 5 %" in reasons[3]
    assert reasons[4] == REASON_CONSTANT
