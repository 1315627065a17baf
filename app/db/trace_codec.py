"""Storage encodings of raw strain traces: named, versioned, pure functions of numpy arrays.

A passage's traces are one array, shape (n_sensors, n_samples), microstrain. The row that
stores them (``passage_traces``) also stores the encoding's name, and the quantisation step
where the encoding has one, so a row written under any encoding stays readable; a name's
byte format never changes (a new format gets a new name).

Encodings
---------
``"f32le"`` (legacy, lossless)
    float32 little-endian, row-major: 4 bytes a sample (108 KB for 15 x 1,800 samples).
``"q-delta-zstd-v1"`` (default)
    1. Quantise: ``q = rint(x / step)`` as int64, ``step`` in microstrain (stored per row).
    2. Delta-code each sensor's row along time: the first sample as is, then ``q[k] - q[k-1]``.
    3. Zigzag (``0, -1, 1, -2, ... -> 0, 1, 2, 3, ...``), so small deltas of either sign
       are small unsigned integers, in the narrowest of 1, 2, 4 or 8 bytes that holds them all.
    4. Byte planes: all low bytes, then all next bytes, ... (a plane of high bytes that are
       all zero costs zstd almost nothing; interleaved, they cost a byte-level model more).
    5. zstd at level `ZSTD_LEVEL`, after a 9-byte header ``<BII``: width in bytes,
       n_sensors, n_samples (checked on decode against the shape the caller expects).

    Decoding gives ``q * step`` in float64, and ``|x - decoded| <= step / 2`` for every
    sample. With a power-of-two step (the default) ``x / step`` and ``q * step`` are exact
    in binary floating point, so the bound holds exactly; with another step each of the two
    operations adds a rounding of at most ``2**-53 |x|``.

Resolution
----------
`DEFAULT_STEP_MICROSTRAIN` = 2**-7 microstrain (0.0078125), so the error is at most
2**-8 = 0.0039 microstrain. Foil strain gauges with their bridge amplifiers resolve about
0.1 to 1 microstrain, so the error is 25 to 250 times under the gauge's own resolution, and
the rounding adds ``step**2 / 12`` (a standard deviation of 0.0023 microstrain) to the
measurement noise: 0.006 % of the noise variance of the simulator's 2 %-of-peak noise on a
15 microstrain peak. The DAF of a sensor whose peak static strain is ``S`` moves by at most
``(step / 2)(1 + DAF) / (S - step / 2)`` (see `daf_change_bound`). The step is a power of two,
the one nearest 0.01 microstrain from below; 2**-10 (about 0.001) would cost 3 bits a sample
more (about 14 KB a passage) for an error nobody can measure.

Why it pays: the noise sets the size. A delta of white noise of standard deviation sigma has
an entropy of about ``log2(sqrt(2 pi e) sqrt(2) sigma / step)`` bits, 7.8 to 8.7 bits a sample
for the simulator's passages (sigma 0.3-0.55 microstrain), against 32 bits raw: measured 8.9
bits, 29.9 KB against 108 KB of float32 traces, and 35 KB against 116 KB per passage in
PostgreSQL with every table and index (``bench/bench_storage.py``). Bit planes instead of
byte planes save 0.4 bit a sample at sigma 0.5-0.8 microstrain (none at 0.3) for twice the
time: not taken. Lossless (byte-shuffled float32 + zstd) gives 85 KB: not close enough.

Examples
--------
>>> import numpy as np
>>> strain = np.array([[0.0, 1.25, 2.5, 40.003], [-3.0, -3.0, -3.0, -3.0]], dtype=np.float32)
>>> encoded = encode_traces(strain)
>>> encoded.encoding, encoded.step_microstrain
('q-delta-zstd-v1', 0.0078125)
>>> decoded = decode_traces(encoded.data, encoded.encoding, encoded.step_microstrain, 2, 4)
>>> bool(np.all(np.abs(decoded - strain) <= encoded.step_microstrain / 2))
True
>>> legacy = encode_traces(strain, F32LE)
>>> np.array_equal(decode_traces(legacy.data, legacy.encoding, None, 2, 4), strain)
True
"""

from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass

import numpy as np
import zstandard
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_ENCODING",
    "DEFAULT_STEP_MICROSTRAIN",
    "ENCODINGS",
    "F32LE",
    "Q_DELTA_ZSTD_V1",
    "ZSTD_LEVEL",
    "EncodedTraces",
    "TraceDecodeError",
    "daf_change_bound",
    "decode_traces",
    "encode_traces",
]

F32LE = "f32le"
Q_DELTA_ZSTD_V1 = "q-delta-zstd-v1"
ENCODINGS = (F32LE, Q_DELTA_ZSTD_V1)
DEFAULT_ENCODING = Q_DELTA_ZSTD_V1
DEFAULT_STEP_MICROSTRAIN = 2.0**-7
# Level 3 (zstd's own default), measured on 200 simulator passages (bench/bench_storage.py, load
# 1.2): 29.9 KB in 0.16 ms; level 1 is 0.8 % larger for no time saved, level 9 1.7 % smaller at
# 4.8 times the time, level 19 3.3 % smaller at 90 times the time.
ZSTD_LEVEL = 3
# |x| / step must stay under this: q and its deltas stay exact in float64 and int64.
MAX_QUANTISED = 2.0**52
# Under this, float32 traces with a power-of-two step are quantised in 32 bits (`_zigzag_deltas_32`).
_MAX_QUANTISED_32 = 2.0**30

_HEADER = struct.Struct("<BII")  # width in bytes, n_sensors, n_samples
_WIDTHS = (1, 2, 4, 8)
# A zstd context is not safe for concurrent use by two threads (the API runs ingestion in
# a thread pool); one per thread, made on first use, saves ~0.05 ms a call.
_local = threading.local()


class TraceDecodeError(ValueError):
    """Stored trace bytes that do not decode to the expected shape (corrupt or truncated)."""


@dataclass(frozen=True)
class EncodedTraces:
    """Traces as stored: the three ``passage_traces`` columns that describe them.

    Attributes
    ----------
    encoding : str
        One of `ENCODINGS`.
    step_microstrain : float or None
        Quantisation step, microstrain; None for a lossless encoding.
    data : bytes
        The encoded traces.
    """

    encoding: str
    step_microstrain: float | None
    data: bytes


def _compressor(level: int) -> zstandard.ZstdCompressor:
    compressors = getattr(_local, "compressors", None)
    if compressors is None:
        compressors = _local.compressors = {}
    compressor = compressors.get(level)
    if compressor is None:
        compressor = compressors[level] = zstandard.ZstdCompressor(level=level)
    return compressor


def _decompressor() -> zstandard.ZstdDecompressor:
    decompressor = getattr(_local, "decompressor", None)
    if decompressor is None:
        decompressor = _local.decompressor = zstandard.ZstdDecompressor()
    return decompressor


def encode_traces(
    strain_microstrain: ArrayLike,
    encoding: str = DEFAULT_ENCODING,
    step_microstrain: float = DEFAULT_STEP_MICROSTRAIN,
    *,
    zstd_level: int = ZSTD_LEVEL,
) -> EncodedTraces:
    """Encode a passage's traces for storage.

    Parameters
    ----------
    strain_microstrain : array_like, shape (n_sensors, n_samples)
        Strain, microstrain, finite; float32 or float64.
    encoding : str, optional
        One of `ENCODINGS` (default `DEFAULT_ENCODING`).
    step_microstrain : float, optional
        Quantisation step of ``"q-delta-zstd-v1"``, microstrain, > 0; ignored by ``"f32le"``.
    zstd_level : int, optional
        zstd compression level (default `ZSTD_LEVEL`); any level decodes the same way.

    Returns
    -------
    EncodedTraces
        ``step_microstrain`` is None for ``"f32le"``.

    Raises
    ------
    ValueError
        Unknown encoding, not 2-D, a non-finite value, a step that is not positive and
        finite, or ``max |x| / step >= 2**52``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 1800)
    >>> strain = 20.0 * np.sin(np.pi * t) * np.ones((15, 1))  # 15 gauges, 1,800 samples
    >>> len(encode_traces(strain, F32LE).data)
    108000
    >>> len(encode_traces(strain).data) < 3000  # smooth, noise-free: deltas of a few steps
    True
    """
    x = np.asarray(strain_microstrain)
    if x.ndim != 2:
        raise ValueError(f"traces must be 2-D (n_sensors, n_samples), got shape {x.shape}")
    # max and min propagate a NaN, and an infinity is its own extreme: two reductions, no temporary.
    lowest, highest = (float(x.min()), float(x.max())) if x.size else (0.0, 0.0)
    if not (np.isfinite(lowest) and np.isfinite(highest)):
        raise ValueError("traces must be finite")
    if encoding == F32LE:
        return EncodedTraces(F32LE, None, np.ascontiguousarray(x, dtype="<f4").tobytes())
    if encoding != Q_DELTA_ZSTD_V1:
        raise ValueError(f"unknown trace encoding {encoding!r}; known: {', '.join(ENCODINGS)}")
    step = float(step_microstrain)
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"step_microstrain must be positive and finite, got {step_microstrain!r}")
    largest_quantised = max(-lowest, highest) / step
    if largest_quantised >= MAX_QUANTISED:
        raise ValueError(f"|strain| / step must stay under 2**52 (step {step} microstrain)")
    if x.dtype == np.float32 and _float32_scale_is_exact(step) and largest_quantised < _MAX_QUANTISED_32:
        zigzag = _zigzag_deltas_32(x, step)
    else:
        zigzag = _zigzag_deltas_64(x, step)
    largest = int(zigzag.max()) if zigzag.size else 0
    width = next(w for w in _WIDTHS if largest < 1 << (8 * w))
    # Header and byte planes written into one buffer. Plane k is the values shifted right by k
    # bytes, truncated to uint8 on assignment: contiguous passes, where gathering each value's
    # bytes through a transposed view strode across memory.
    buffer = np.empty(_HEADER.size + zigzag.size * width, dtype=np.uint8)
    _HEADER.pack_into(buffer.data, 0, width, x.shape[0], x.shape[1])
    planes = buffer[_HEADER.size :].reshape(width, zigzag.size)
    values = zigzag.reshape(-1)
    planes[0] = values
    for byte in range(1, width):
        planes[byte] = values >> (8 * byte)
    return EncodedTraces(Q_DELTA_ZSTD_V1, step, _compressor(zstd_level).compress(buffer.data))


def _float32_scale_is_exact(step: float) -> bool:
    """Whether ``1 / step`` is a power of two that float32 holds as a normal number."""
    return math.frexp(step)[0] == 0.5 and 2.0**-126 <= 1.0 / step <= 2.0**127


def _zigzag_deltas_64(x: NDArray, step: float) -> NDArray[np.unsignedinteger]:
    """Steps 1 to 3 in int64: any float input and step with ``|x| / step < 2**52``."""
    q = np.rint(x.astype(np.float64) / step).astype(np.int64)
    delta = np.empty_like(q)
    delta[:, :1] = q[:, :1]
    np.subtract(q[:, 1:], q[:, :-1], out=delta[:, 1:])
    return ((delta << 1) ^ (delta >> 63)).view(np.uint64)


def _zigzag_deltas_32(x: NDArray[np.float32], step: float) -> NDArray[np.unsignedinteger]:
    """Steps 1 to 3 in 32 bits, for float32 traces and a power-of-two step: the same integers as
    `_zigzag_deltas_64` (the encoded bytes are identical) through half the memory.

    Exact: ``x * (1 / step)`` only changes a float32's exponent, so it is ``x / step`` in float64
    (a float32 has no bits below its last one to lose, and a subnormal result is under 1/2,
    rounding to 0 either way); `rint` of the same number is the same integer. ``|q| < 2**30``
    keeps every delta inside int32 and its zigzag inside uint32.
    """
    scaled = x * np.float32(1.0 / step)
    np.rint(scaled, out=scaled)
    q = scaled.astype(np.int32)
    delta = np.empty_like(q)
    delta[:, :1] = q[:, :1]
    np.subtract(q[:, 1:], q[:, :-1], out=delta[:, 1:])
    zigzag = delta << 1
    zigzag ^= delta >> 31
    return zigzag.view(np.uint32)


def _join_planes(planes: NDArray[np.uint8]) -> NDArray[np.unsignedinteger]:
    """Byte planes, shape (width, n), low byte first, back to n unsigned integers of that width.

    Shifted and or-ed plane by plane, each a contiguous pass: the transposed copy that gathered
    each value's bytes instead (``planes.T`` made contiguous) strides across memory, and cost
    the decode about as much as its cumulative sum. The same integers either way.
    """
    width = planes.shape[0]
    if width == 1:
        return planes[0]
    joined = planes[width - 1].astype(f"<u{width}")
    for plane in planes[width - 2 :: -1]:
        joined <<= 8
        joined |= plane
    return joined


def decode_traces(
    data: bytes,
    encoding: str,
    step_microstrain: float | None,
    n_sensors: int,
    n_samples: int,
) -> NDArray[np.floating]:
    """Stored traces back to an array, shape (n_sensors, n_samples), microstrain.

    Parameters
    ----------
    data : bytes
        As `encode_traces` made it.
    encoding : str
        The encoding it was made with (one of `ENCODINGS`).
    step_microstrain : float or None
        Its quantisation step, microstrain (None for ``"f32le"``).
    n_sensors, n_samples : int
        The shape expected; a mismatch is an error, never a reshaped guess.

    Returns
    -------
    ndarray, shape (n_sensors, n_samples)
        ``"f32le"``: float32, the stored values exactly (a read-only view of `data`).
        ``"q-delta-zstd-v1"``: float64, ``q * step``, within ``step / 2`` of what was encoded.

    Raises
    ------
    TraceDecodeError
        (a ValueError) Unknown encoding, missing step, corrupt or truncated data, or a
        shape other than the one expected.

    Examples
    --------
    >>> import numpy as np
    >>> strain = np.array([[1.0, -2.0, 1000.0]])
    >>> enc = encode_traces(strain, step_microstrain=0.5)
    >>> decode_traces(enc.data, enc.encoding, enc.step_microstrain, 1, 3)
    array([[   1.,   -2., 1000.]])
    >>> decode_traces(enc.data, enc.encoding, enc.step_microstrain, 1, 4)  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    TraceDecodeError: stored traces are (1, 3), expected (1, 4)
    """
    if encoding == F32LE:
        if len(data) != 4 * n_sensors * n_samples:
            raise TraceDecodeError(
                f"{len(data)} bytes of float32 traces, expected {4 * n_sensors * n_samples} "
                f"for ({n_sensors}, {n_samples})"
            )
        return np.frombuffer(data, dtype="<f4").reshape(n_sensors, n_samples)
    if encoding != Q_DELTA_ZSTD_V1:
        raise TraceDecodeError(f"unknown trace encoding {encoding!r}; known: {', '.join(ENCODINGS)}")
    if step_microstrain is None or not (np.isfinite(step_microstrain) and step_microstrain > 0):
        raise TraceDecodeError(f"encoding {encoding} needs a positive step, got {step_microstrain!r}")
    n = n_sensors * n_samples
    try:
        raw = _decompressor().decompress(bytes(data), max_output_size=_HEADER.size + 8 * n)
    except zstandard.ZstdError as exc:
        raise TraceDecodeError(f"stored traces do not decompress: {exc}") from exc
    if len(raw) < _HEADER.size:
        raise TraceDecodeError("stored traces are shorter than their header")
    width, rows, columns = _HEADER.unpack_from(raw)
    if (rows, columns) != (n_sensors, n_samples):
        raise TraceDecodeError(f"stored traces are ({rows}, {columns}), expected ({n_sensors}, {n_samples})")
    if width not in _WIDTHS or len(raw) != _HEADER.size + width * n:
        raise TraceDecodeError(f"stored traces have {len(raw)} bytes, not {n} samples of width {width}")
    planes = np.frombuffer(raw, dtype=np.uint8, offset=_HEADER.size).reshape(width, n)
    # Zigzag undone in the stored width and summed straight into float64, the result scaled in
    # place: 1 MB of temporaries for 15 x 4,000 samples of width 2 where widening to 64-bit
    # integers first took 3.5 MB, which evicted the worker's caches (the f1 step after the
    # decode ran at half speed). Exact: |q| < 2**52 (`encode_traces`), so every partial sum is an
    # integer float64 holds exactly, and q * step is the same product as from an int64 q.
    zigzag = _join_planes(planes)
    sign = zigzag & 1
    np.negative(sign, out=sign)  # 0 or all ones, in the unsigned width
    delta = zigzag >> 1
    delta ^= sign
    q = np.cumsum(delta.view(f"<i{width}").reshape(n_sensors, n_samples), axis=1, dtype=np.float64)
    q *= float(step_microstrain)
    return q


def daf_change_bound(daf: ArrayLike, peak_static_microstrain: ArrayLike, step_microstrain: float) -> NDArray:
    """Largest change of a DAF when every sample moves by at most ``step / 2``.

    ``DAF = max(total) / max(static)``; the moving-average static estimate of samples that
    each move by at most ``e = step / 2`` moves by at most ``e`` too, and so do both maxima,
    so ``|DAF' - DAF| <= (T + e) / (S - e) - T / S = e (1 + DAF) / (S - e)``.

    Parameters
    ----------
    daf : array_like
        DAF before quantisation.
    peak_static_microstrain : array_like
        ``S``, the peak static strain estimate, microstrain; broadcast against `daf`; > e.
    step_microstrain : float
        Quantisation step, microstrain.

    Returns
    -------
    ndarray
        Bound on ``|DAF' - DAF|``, same shape as the broadcast inputs.

    Examples
    --------
    >>> round(float(daf_change_bound(1.1, 20.0, 2.0**-7)), 7)  # DAF 1.1, 20 microstrain peak
    0.0004102
    """
    e = 0.5 * float(step_microstrain)
    s = np.asarray(peak_static_microstrain, dtype=np.float64)
    return e * (1.0 + np.asarray(daf, dtype=np.float64)) / (s - e)
