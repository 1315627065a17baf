"""Moving-average static estimate: closed-form and hand-worked cases (paper section 3)."""

import numpy as np
import pytest

from app.analysis.static_estimate import filter_span_samples, moving_average_static


def odd_padded_reference(x: np.ndarray, span: int) -> np.ndarray:
    """Independent reference: explicit pad loop (one reflection), then np.convolve."""
    h = (span - 1) // 2
    n = len(x)
    left = [2 * x[0] - x[k] for k in range(h, 0, -1)]
    right = [2 * x[n - 1] - x[n - 1 - k] for k in range(1, h + 1)]
    padded = np.concatenate((left, x, right))
    return np.convolve(padded, np.ones(span) / span, mode="valid")


@pytest.mark.parametrize(
    ("rate_hz", "f1_hz", "expected"),
    [
        (1000.0, 4.24, 235),  # 235.85: 235 is 0.85 away, 237 is 1.15 away
        (1000.0, 1000.0 / 236.9, 237),  # 236.9 -> 237
        (1000.0, 1000.0 / 234.9, 235),  # 234.9 -> 235
        (1000.0, 4.0, 251),  # 250 exactly: tie between 249 and 251, the larger is taken
        (2.0, 1.0, 3),  # tie between 1 and 3
        (1.0, 1.0, 1),
        (100.0, 1000.0, 1),  # less than one sample per period: never below 1
        (200.0, 4.24, 47),  # 47.17
    ],
)
def test_filter_span_is_nearest_odd(rate_hz, f1_hz, expected):
    assert filter_span_samples(rate_hz, f1_hz) == expected


@pytest.mark.parametrize(
    ("rate_hz", "f1_hz"),
    [(0.0, 4.0), (1000.0, 0.0), (-1.0, 4.0), (float("nan"), 4.0), (1000.0, float("inf"))],
)
def test_filter_span_rejects_bad_inputs(rate_hz, f1_hz):
    with pytest.raises(ValueError):
        filter_span_samples(rate_hz, f1_hz)


@pytest.mark.parametrize("span", [1, 3, 235, 1999, 3999, 4001, 9001])
def test_constant_is_unchanged(span):
    x = np.full((3, 2000), 17.25)
    np.testing.assert_allclose(moving_average_static(x, span), x, rtol=0, atol=1e-11)


@pytest.mark.parametrize(("n", "span"), [(2000, 235), (10, 19), (10, 21), (10, 51), (5, 15), (2, 7)])
def test_ramp_is_unchanged_including_the_ends(n, span):
    # Odd padding continues a straight line, so the average of a line is the line itself,
    # also when the span is longer than the record (repeated reflection).
    x = 3.0 * np.arange(n) - 2.5
    np.testing.assert_allclose(moving_average_static(x, span), x, rtol=0, atol=1e-9)


def test_impulse_spreads_to_one_over_span():
    x = np.zeros(50)
    x[20] = 1.0
    expected = np.zeros(50)
    expected[18:23] = 0.2  # span 5: the impulse is seen by the 5 windows centred on 18..22
    np.testing.assert_allclose(moving_average_static(x, 5), expected, atol=1e-15)


def test_impulse_next_to_the_start_meets_its_mirror_image():
    # x = [0, 1, 0, ...], span 5. Odd padding: x(-1) = 2*0 - x[1] = -1, x(-2) = 2*0 - x[2] = 0.
    # y[0] = (0 - 1 + 0 + 1 + 0) / 5 = 0, y[1] = (-1 + 0 + 1 + 0 + 0) / 5 = 0,
    # y[2] = (x0..x4) / 5 = 0.2, y[3] = (x1..x5) / 5 = 0.2, y[4] = (x2..x6) / 5 = 0.
    x = np.zeros(10)
    x[1] = 1.0
    expected = np.array([0.0, 0.0, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(moving_average_static(x, 5), expected, atol=1e-15)


def test_end_rule_first_and_last_samples_are_kept():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 600)).cumsum(axis=1)
    y = moving_average_static(x, 235)
    np.testing.assert_allclose(y[:, 0], x[:, 0], atol=1e-10)
    np.testing.assert_allclose(y[:, -1], x[:, -1], atol=1e-10)


def test_record_starting_at_zero_filters_to_zero_at_the_start():
    t = np.arange(1500) / 1000.0
    x = 20.0 * np.sin(np.pi * t / 1.5) + 2.0 * np.sin(2 * np.pi * 4.24 * t)  # starts at 0
    assert moving_average_static(x, 235)[0] == pytest.approx(0.0, abs=1e-11)


def test_sinusoid_at_f1_with_whole_samples_per_period_is_removed():
    rate_hz = 1000.0
    f1_hz = rate_hz / 201.0  # exactly 201 samples per period
    span = filter_span_samples(rate_hz, f1_hz)
    assert span == 201
    t = np.arange(2010) / rate_hz
    trend = 0.01 * np.arange(2010)
    x = trend + 5.0 * np.sin(2 * np.pi * f1_hz * t + 0.3)
    y = moving_average_static(x, span)
    interior = slice(100, 2010 - 100)  # windows that do not reach the padding
    np.testing.assert_allclose(y[interior], trend[interior], atol=1e-9)


def test_span_longer_than_record_matches_hand_built_repeated_reflection():
    x = np.array([0.0, 1.0, 4.0, 9.0, 16.0])
    # Reflect about x[0] and x[4] repeatedly (point symmetry), hand-written for t = -7 .. 11:
    extended = np.array(
        [-31, -28, -23, -16, -9, -4, -1, 0, 1, 4, 9, 16, 23, 28, 31, 32, 33, 36, 41], dtype=float
    )
    expected = np.array([extended[i : i + 15].mean() for i in range(5)])
    np.testing.assert_allclose(moving_average_static(x, 15), expected, atol=1e-12)
    assert expected[0] == 0.0  # the end rule holds here too


def test_matches_explicit_padding_and_convolution_on_random_data():
    rng = np.random.default_rng(7)
    x = rng.normal(size=(15, 700)) * 10 + 30
    y = moving_average_static(x.astype(np.float32), 235)
    for row_in, row_out in zip(x.astype(np.float32).astype(np.float64), y):
        np.testing.assert_allclose(row_out, odd_padded_reference(row_in, 235), rtol=0, atol=1e-9)


def test_one_dimensional_input_and_float64_output():
    x = np.linspace(0, 1, 300, dtype=np.float32) ** 2
    y1 = moving_average_static(x, 31)
    y2 = moving_average_static(x[np.newaxis, :], 31)
    assert y1.shape == (300,) and y1.dtype == np.float64
    np.testing.assert_array_equal(y1, y2[0])


def test_single_sample_and_unit_span_are_identity():
    np.testing.assert_array_equal(moving_average_static(np.array([3.0]), 235), [3.0])
    x = np.arange(6.0) ** 3
    np.testing.assert_array_equal(moving_average_static(x, 1), x)


@pytest.mark.parametrize("span", [0, -3, 4, 2.5])
def test_rejects_bad_spans(span):
    with pytest.raises(ValueError):
        moving_average_static(np.zeros(10), span)


def test_rejects_empty_record():
    with pytest.raises(ValueError):
        moving_average_static(np.zeros((3, 0)), 5)
