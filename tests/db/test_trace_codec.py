"""Trace encodings: round trip, the quantisation bound, a frozen byte format, corrupt input."""

from __future__ import annotations

import doctest
import math
import struct
import threading
from collections.abc import Callable

import numpy as np
import pytest
import zstandard
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from app.analysis.passage import analyse_passage
from app.analysis.static_estimate import filter_span_samples, moving_average_static
from app.db import trace_codec
from app.db.trace_codec import (
    DEFAULT_STEP_MICROSTRAIN,
    F32LE,
    Q_DELTA_ZSTD_V1,
    TraceDecodeError,
    daf_change_bound,
    decode_traces,
    encode_traces,
)
from tests.synthetic import synthetic_passage

STEP = DEFAULT_STEP_MICROSTRAIN


def round_trip(x: np.ndarray, encoding: str = Q_DELTA_ZSTD_V1, step: float = STEP) -> np.ndarray:
    encoded = encode_traces(x, encoding, step)
    return decode_traces(encoded.data, encoded.encoding, encoded.step_microstrain, *np.shape(x))


def test_the_docstring_examples_run() -> None:
    result = doctest.testmod(trace_codec, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 8 and result.failed == 0


def test_the_step_is_a_power_of_two_well_under_a_gauges_resolution() -> None:
    assert math.log2(STEP) == int(math.log2(STEP))  # x / step and q * step exact in binary
    assert STEP / 2 <= 0.1 / 20  # error at most 1/20 of the finest gauge resolution, 0.1 microstrain


def test_a_hand_computed_case() -> None:
    # step 0.25: q = rint(x / 0.25) = [0, 1, -1, 4, 4]; rint rounds half to even (0.625 / 0.25 = 2.5 -> 2).
    x = np.array([[0.0, 0.3, -0.3, 1.0, 1.1], [0.625, 0.625, 0.0, 0.0, 0.0]])
    decoded = round_trip(x, step=0.25)
    np.testing.assert_array_equal(decoded, [[0.0, 0.25, -0.25, 1.0, 1.0], [0.5, 0.5, 0.0, 0.0, 0.0]])
    assert decoded.dtype == np.float64


def test_the_byte_format_of_v1_is_what_its_docstring_says() -> None:
    x = np.array([[0.0, 0.3, -0.3, 1.0], [2.0, 2.0, 2.0, 2.0]])
    raw = zstandard.ZstdDecompressor().decompress(encode_traces(x, step_microstrain=0.25).data)
    # q = [0, 1, -1, 4], [8, 8, 8, 8]; deltas [0, 1, -2, 5], [8, 0, 0, 0];
    # zigzag [0, 2, 3, 10], [16, 0, 0, 0]; all under 256: width 1, one plane.
    assert raw == struct.pack("<BII", 1, 2, 4) + bytes([0, 2, 3, 10, 16, 0, 0, 0])


def test_a_row_written_today_stays_readable() -> None:
    # Frozen bytes of "q-delta-zstd-v1" (step 0.25): a change of the format fails this test
    # (a new format must get a new name, and old rows must keep decoding).
    frozen = bytes.fromhex("28b52ffd2019c90000020200000004000000000203020f0000000000000800000000")
    decoded = decode_traces(frozen, Q_DELTA_ZSTD_V1, 0.25, 2, 4)
    np.testing.assert_array_equal(decoded, [[0.0, 0.25, -0.25, 256.0], [-2.0, -2.0, -2.0, -2.0]])


def test_the_frozen_bytes_are_what_the_encoder_makes() -> None:
    x = np.array([[0.0, 0.25, -0.25, 256.0], [-2.0, -2.0, -2.0, -2.0]])
    raw = zstandard.ZstdDecompressor().decompress(encode_traces(x, step_microstrain=0.25).data)
    frozen = bytes.fromhex("28b52ffd2019c90000020200000004000000000203020f0000000000000800000000")
    assert raw == zstandard.ZstdDecompressor().decompress(frozen)


@pytest.mark.parametrize("width", [1, 2, 4, 8])
def test_each_width_decodes_the_ends_of_its_range_exactly(width: int) -> None:
    # The decoder undoes the zigzag in the stored width and sums straight into float64; checked
    # against Python integers on hand-made planes whose deltas reach the ends of the width's
    # range (for width 8, of the 2**52 the encoder allows), so a wrong sign, width or overflow
    # fails here.
    top = min(8 * width - 1, 51)
    lo, hi = -(1 << top), (1 << top) - 1
    deltas = [[lo, hi, lo, 0, hi, -1, 1], [hi, lo, hi, lo, 0, 0, lo + 1]]
    zigzag = [2 * d if d >= 0 else -2 * d - 1 for row in deltas for d in row]
    planes = b"".join(bytes((z >> (8 * k)) & 0xFF for z in zigzag) for k in range(width))
    data = zstandard.ZstdCompressor().compress(struct.pack("<BII", width, 2, 7) + planes)
    decoded = decode_traces(data, Q_DELTA_ZSTD_V1, 0.5, 2, 7)
    expected = [[0.5 * sum(row[: k + 1]) for k in range(7)] for row in deltas]
    assert decoded.dtype == np.float64
    np.testing.assert_array_equal(decoded, expected)


@settings(max_examples=200, deadline=None)
@given(
    hnp.arrays(
        np.float32,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=40),
        elements=st.floats(-1e6, 1e6, width=32),
    )
)
def test_error_is_at_most_half_a_step(x: np.ndarray) -> None:
    decoded = round_trip(x)
    assert decoded.shape == x.shape
    assert np.all(np.abs(decoded - x.astype(np.float64)) <= STEP / 2)


@settings(max_examples=300, deadline=None)
@given(
    hnp.arrays(
        np.float32,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=40),
        # Exact half steps (where rounding to even decides) and the ends of the schema's range.
        elements=st.floats(-1e6, 1e6, width=32) | st.sampled_from([0.5 * STEP, -1.5 * STEP, 2.0**-21, -1e6]),
    ),
    st.sampled_from([STEP, 2.0**-10, 1.0, 4.0, 2.0**-20]),
)
def test_float32_traces_encode_to_the_same_bytes_as_their_float64_values(x: np.ndarray, step: float) -> None:
    # float32 input with a power-of-two step takes the 32-bit quantiser; the same values as
    # float64 take the 64-bit one. One byte format: the two must agree byte for byte.
    narrow = encode_traces(x, step_microstrain=step)
    wide = encode_traces(x.astype(np.float64), step_microstrain=step)
    assert narrow == wide


def test_float32_traces_beyond_the_32_bit_range_take_the_64_bit_quantiser() -> None:
    # |x| / step of 2**31: the 32-bit path would overflow int32; the encoder must not take it.
    x = np.array([[2.0**31 * 2.0**-20, -(2.0**31) * 2.0**-20, 0.0]], dtype=np.float32)
    encoded = encode_traces(x, step_microstrain=2.0**-20)
    assert encoded == encode_traces(x.astype(np.float64), step_microstrain=2.0**-20)
    decoded = decode_traces(encoded.data, encoded.encoding, encoded.step_microstrain, 1, 3)
    np.testing.assert_array_equal(decoded, x.astype(np.float64))


@settings(max_examples=100, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=20),
        elements=st.floats(-1e6, 1e6),
    ),
    st.sampled_from([0.01, 0.001, 0.3, 1e-5]),
)
def test_a_decimal_step_adds_only_float64_rounding(x: np.ndarray, step: float) -> None:
    decoded = round_trip(x, step=step)
    assert np.all(np.abs(decoded - x) <= step / 2 + 4 * 2.0**-53 * np.abs(x))


@pytest.mark.parametrize(
    ("x", "width"),
    [
        (np.full((3, 50), -1e6), 4),  # the schema's largest |strain|, negative, constant
        (np.array([[1e6, -1e6, 1e6]]), 4),  # deltas of 2e6 / step = 2.6e8 steps: zigzag > 2**16
        (np.array([[2.0**50 * STEP, -(2.0**50) * STEP]]), 8),
        (np.array([[0.0] * 7]), 1),
        (np.array([[-3.0], [5.5], [0.001]]), 2),  # one sample per sensor
    ],
)
def test_large_negative_constant_and_single_samples(x: np.ndarray, width: int) -> None:
    encoded = encode_traces(x)
    raw = zstandard.ZstdDecompressor().decompress(encoded.data)
    assert raw[0] == width
    decoded = decode_traces(encoded.data, encoded.encoding, encoded.step_microstrain, *x.shape)
    assert np.all(np.abs(decoded - x) <= STEP / 2)


def test_a_constant_trace_costs_almost_nothing() -> None:
    assert len(encode_traces(np.full((15, 1800), 12.345)).data) < 100


def test_no_samples_at_all() -> None:
    assert round_trip(np.zeros((3, 0))).shape == (3, 0)
    assert round_trip(np.zeros((0, 5))).shape == (0, 5)


def test_f32le_is_the_stored_float32_exactly() -> None:
    x = np.random.default_rng(0).normal(0, 30, (15, 100)).astype(np.float32)
    encoded = encode_traces(x, F32LE)
    assert encoded.step_microstrain is None and encoded.data == x.astype("<f4").tobytes()
    decoded = decode_traces(encoded.data, F32LE, None, 15, 100)
    assert decoded.dtype == np.float32 and np.array_equal(decoded, x)


def test_noise_sets_the_size_near_its_entropy() -> None:
    # A delta of white noise of std sigma has std sigma sqrt(2); quantised at `step`, its
    # entropy is about 0.5 log2(2 pi e 2 sigma^2) - log2(step) bits a sample. The coder cannot
    # beat it by more than the deltas' correlation allows; byte planes + zstd waste 0.1 bit at
    # sigma 0.3 microstrain (the simulator's noise) and 1.7 bits at sigma 2 (bit planes would
    # waste less, at twice the time; measured, not worth it at the simulator's noise).
    rng = np.random.default_rng(1)
    for sigma in (0.3, 2.0):
        x = rng.normal(0.0, sigma, (15, 1800))
        bits = 8 * len(encode_traces(x).data) / x.size
        entropy = 0.5 * math.log2(2 * math.pi * math.e * 2 * sigma**2) - math.log2(STEP)
        assert entropy - 0.1 <= bits <= entropy + 2.0, (sigma, bits, entropy)


def test_the_dafs_move_by_no_more_than_the_bound() -> None:
    for speed_m_s, seed in ((12.0, 1), (17.3, 2), (24.0, 3)):
        record = synthetic_passage(speed_m_s, noise_microstrain=0.5, seed=seed, dynamic_phase_rad=seed)
        x = record.total_microstrain.astype(np.float32)
        args = (record.sampling_rate_hz, 4.24, speed_m_s, 0.3, record.axle_spacings_m)
        before = analyse_passage(x, *args).daf
        after = analyse_passage(round_trip(x), *args).daf
        static = moving_average_static(x, filter_span_samples(record.sampling_rate_hz, 4.24))
        bound = daf_change_bound(before, static.max(axis=1), STEP)
        assert np.all(np.abs(after - before) <= bound)
        assert np.any(after != before)  # the quantisation is real: the check can fail


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda data: data[:-3], "do not decompress"),
        (lambda data: data[:4] + bytes([data[4] ^ 0xFF]) + data[5:], None),
        (lambda data: b"", "do not decompress"),
    ],
)
def test_corrupt_data_is_a_value_error(mutate: Callable[[bytes], bytes], message: str | None) -> None:
    encoded = encode_traces(np.random.default_rng(2).normal(0, 5, (4, 300)))
    with pytest.raises(TraceDecodeError, match=message) as info:
        decode_traces(mutate(encoded.data), encoded.encoding, encoded.step_microstrain, 4, 300)
    assert isinstance(info.value, ValueError)  # the worker rejects the passage, as for any bad data


def test_wrong_shape_step_or_encoding_is_refused() -> None:
    x = np.ones((4, 300))
    encoded = encode_traces(x)
    for n_sensors, n_samples in ((4, 301), (2, 600), (8, 150)):
        with pytest.raises(TraceDecodeError, match="expected"):
            decode_traces(encoded.data, encoded.encoding, STEP, n_sensors, n_samples)
    with pytest.raises(TraceDecodeError, match="step"):
        decode_traces(encoded.data, encoded.encoding, None, 4, 300)
    with pytest.raises(TraceDecodeError, match="unknown"):
        decode_traces(encoded.data, "q-delta-zstd-v9", STEP, 4, 300)
    legacy = encode_traces(x, F32LE)
    with pytest.raises(TraceDecodeError, match="expected 4800"):
        decode_traces(legacy.data[:-8], F32LE, None, 4, 300)


@pytest.mark.parametrize(
    ("x", "kwargs", "message"),
    [
        (np.array([[1.0, np.nan]]), {}, "finite"),
        (np.array([[1.0, np.inf]]), {"encoding": F32LE}, "finite"),
        (np.ones(5), {}, "2-D"),
        (np.ones((2, 2)), {"step_microstrain": 0.0}, "positive"),
        (np.ones((2, 2)), {"step_microstrain": float("nan")}, "positive"),
        (np.ones((2, 2)), {"encoding": "gzip"}, "unknown"),
        (np.array([[2.0**52 * STEP]]), {}, "2\\*\\*52"),
    ],
)
def test_bad_input_to_the_encoder(x: np.ndarray, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        encode_traces(x, **kwargs)


def test_threads_encode_and_decode_at_once() -> None:
    rng = np.random.default_rng(3)
    arrays = [rng.normal(0, 10, (15, 500)) for _ in range(8)]
    errors: list[BaseException] = []

    def work(x: np.ndarray) -> None:
        try:
            for _ in range(20):
                assert np.all(np.abs(round_trip(x) - x) <= STEP / 2)
        except BaseException as exc:  # collected: an assertion in a thread would be lost
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(x,)) for x in arrays]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []


def test_every_zstd_level_decodes_to_the_same_values() -> None:
    x = np.random.default_rng(4).normal(0, 3, (15, 400))
    reference = round_trip(x)
    for level in (1, 9, 19):
        encoded = encode_traces(x, zstd_level=level)
        np.testing.assert_array_equal(decode_traces(encoded.data, Q_DELTA_ZSTD_V1, STEP, 15, 400), reference)
