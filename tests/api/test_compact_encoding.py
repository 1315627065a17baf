"""Traces as base64 of little-endian float32 (``strain_encoding: "f32le-base64"``) and gzip bodies."""

from __future__ import annotations

import asyncio
import base64
import gzip
import hashlib
import json
import tracemalloc
import zlib
from typing import Any

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlalchemy import create_engine, update

from app.api.body_limit import INFLATE_CHUNK_BYTES, BodyLimitMiddleware
from app.api.schemas import passages as passage_schemas
from app.api.schemas.json_body import parse_passage_json
from app.api.schemas.passages import decode_f32le_base64, validate_passage
from app.db.models import Passage
from app.services.passage_input import (
    VENDOR_SCALAR_FIELDS,
    canonical_digest,
    float64_digest,
    narrowest_exact,
)
from tests.api.conftest import ClientFactory
from tests.api.helpers import MEASURED_AT, count_rows, stored_trace
from tests.synthetic import bridge_body, passage_body

JSON = {"content-type": "application/json"}
GZIP_JSON = {"content-type": "application/json", "content-encoding": "gzip"}
CODES = [s["code"] for s in bridge_body()["sensors"]]


def f32_b64(values: Any) -> str:
    return base64.b64encode(np.asarray(values, dtype="<f4").tobytes()).decode("ascii")


def as_base64(body: dict) -> dict:
    """The same passage with every trace as base64 of its float32 values."""
    traces = {code: f32_b64(series) for code, series in body["strain_microstrain"].items()}
    return {**body, "strain_encoding": "f32le-base64", "strain_microstrain": traces}


def as_float32_json(body: dict) -> dict:
    """The same passage with every JSON number the float32 value, printed as its float64 repr."""
    traces = {
        code: [float(v) for v in np.asarray(series, dtype=np.float32)]
        for code, series in body["strain_microstrain"].items()
    }
    return {**body, "strain_microstrain": traces}


def new_bridge_passages_path(client: Any) -> str:
    """Register a bridge; its passages' URL."""
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    return f"/v1/bridges/{bridge['id']}/passages"


def digest_of(raw: bytes) -> str:
    passage = validate_passage(parse_passage_json(raw))
    present = [c for c in CODES if c in passage.strain_microstrain]
    strain = np.vstack([passage.strain_microstrain[c] for c in present])
    return canonical_digest(passage, present, strain)


def test_decode_is_exact_little_endian_float32() -> None:
    # Hand-built bytes: 1.0 is 0x3f800000, -2.5 is 0xc0200000 (IEEE 754 binary32), little-endian.
    raw = bytes.fromhex("0000803f000020c0")
    decoded = decode_f32le_base64(base64.b64encode(raw).decode())
    assert decoded is not None and decoded.dtype == np.float32
    assert decoded.tolist() == [1.0, -2.5]
    assert decode_f32le_base64("AAAA=") is None  # bad padding
    assert decode_f32le_base64("AAAAAA==").tolist() == [0.0]  # type: ignore[union-attr]  # 4 bytes
    assert decode_f32le_base64("AAA=") is None  # 2 bytes: not whole float32 values
    assert decode_f32le_base64("AA AA") is None  # not the alphabet
    assert decode_f32le_base64("AAAAAB==") is None  # unused bits set: not the canonical encoding
    assert decode_f32le_base64("AAAA\nAAAA") is None  # no line breaks
    assert decode_f32le_base64("AAAAé===") is None  # not ASCII


def reference_decode(text: str) -> np.ndarray | None:
    """The definition: standard base64 whose decoded bytes re-encode to the very same text."""
    try:
        raw = base64.b64decode(text, validate=True)
    except ValueError:  # binascii.Error is one
        return None
    if len(raw) % 4 or base64.b64encode(raw) != text.encode("ascii"):
        return None
    return np.frombuffer(raw, dtype="<f4").astype(np.float64)


_B64_CHARS = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"


@st.composite
def near_base64(draw: st.DrawFn) -> str:
    """A canonical encoding of 0-13 bytes, then a few edits: characters (the alphabet, ``=``,
    a space, a line break, a non-ASCII letter, ``-_``) changed, inserted or removed."""
    text = list(base64.b64encode(draw(st.binary(max_size=13))).decode())
    chars = st.sampled_from([*_B64_CHARS[:6], "+", "/", "=", " ", "\n", "é", "-", "_"])
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["set", "insert", "delete"]))
        at = draw(st.integers(0, len(text)))
        if kind == "insert":
            text.insert(at, draw(chars))
        elif text and at < len(text):
            if kind == "set":
                text[at] = draw(chars)
            else:
                del text[at]
    return "".join(text)


@settings(max_examples=3000, deadline=None)
@given(near_base64())
def test_decode_accepts_exactly_the_canonical_encodings(text: str) -> None:
    # The fast checks (strict decoding, the length, the last partial group re-encoded) against
    # the whole text re-encoded: the same text accepted, the same values, or both refuse.
    expected, decoded = reference_decode(text), decode_f32le_base64(text)
    if expected is None:
        assert decoded is None, text
    else:
        assert decoded is not None, text
        np.testing.assert_array_equal(decoded, expected)


def test_digest_equal_for_float32_numbers_in_either_encoding() -> None:
    body = passage_body("enc", MEASURED_AT, 20.0, decimals=9)
    b64 = orjson.dumps(as_base64(body))
    exact_json = orjson.dumps(as_float32_json(body))
    assert json.loads(exact_json)["strain_microstrain"]["A1"][5] == float(
        repr(float(np.float32(body["strain_microstrain"]["A1"][5])))
    )
    assert digest_of(b64) == digest_of(exact_json)
    # The original decimals are not float32 values: a different digest, as documented.
    assert digest_of(orjson.dumps(body)) != digest_of(b64)


def test_digest_hashes_float32_values_as_float32_and_other_values_as_float64() -> None:
    # The documented definition, by hand: SHA-256 of the sorted scalar JSON, then the values'
    # bytes, 4 a value when every one is a float32 value, else 8.
    body = passage_body("def", MEASURED_AT, 20.0, n_samples=50, decimals=9)
    exact = validate_passage(as_float32_json(body))
    decimal = validate_passage(body)
    present = [c for c in CODES if c in exact.strain_microstrain]
    for passage, dtype in ((exact, "<f4"), (decimal, "<f8")):
        strain = np.vstack([passage.strain_microstrain[c] for c in present])
        scalars = {
            **{name: getattr(passage, name) for name in VENDOR_SCALAR_FIELDS},
            "passage_id": passage.passage_id,
            "measured_at": passage.measured_at,
            "sensor_codes": present,
            "n_samples": 50,
        }
        expected = hashlib.sha256(orjson.dumps(scalars, option=orjson.OPT_SORT_KEYS))
        expected.update(strain.astype(dtype).tobytes())
        assert canonical_digest(passage, present, strain) == expected.hexdigest()
    # One value off float32 in the last trace (the first trace alone does not decide).
    strain = np.vstack([exact.strain_microstrain[c] for c in present])
    strain[-1, -1] += 1e-12
    assert narrowest_exact(strain).dtype == np.float64
    assert narrowest_exact(strain[:, :-1]).dtype == np.float32


def test_a_row_fingerprinted_as_float64_before_is_recognised_on_retry(
    make_client: ClientFactory, database_url: str
) -> None:
    # Rows stored before float32 values were hashed as such carry their float64 digest.
    client = make_client()
    path = new_bridge_passages_path(client)
    body = as_base64(passage_body("old", MEASURED_AT, 20.0, decimals=9))
    first = client.post(path, content=orjson.dumps(body), headers=JSON)
    assert first.status_code == 202, first.text
    passage = validate_passage(parse_passage_json(orjson.dumps(body)))
    strain = np.vstack([passage.strain_microstrain[c] for c in CODES])
    engine = create_engine(database_url)
    try:
        with engine.begin() as connection:
            connection.execute(
                update(Passage)
                .where(Passage.id == first.json()["id"])
                .values(body_sha256=float64_digest(passage, CODES, strain))
            )
    finally:
        engine.dispose()
    retry = client.post(path, content=orjson.dumps(body), headers=JSON)
    assert retry.status_code == 200, retry.text
    assert retry.json()["id"] == first.json()["id"]
    changed = as_base64(passage_body("old", MEASURED_AT, 21.0, decimals=9))
    assert client.post(path, content=orjson.dumps(changed), headers=JSON).status_code == 409
    assert count_rows(database_url) == (1, 1)


def test_base64_passage_is_stored_and_a_json_retry_of_the_same_numbers_is_200(
    make_client: ClientFactory, database_url: str
) -> None:
    client = make_client()
    path = new_bridge_passages_path(client)
    body = passage_body("enc", MEASURED_AT, 20.0, decimals=9)
    first = client.post(path, content=orjson.dumps(as_base64(body)), headers=JSON)
    assert first.status_code == 202, first.text
    # Stored as the same numbers sent as JSON arrays are (the trace codec may quantise both).
    twin = client.post(
        path, content=orjson.dumps(as_float32_json({**body, "passage_id": "twin"})), headers=JSON
    )
    assert twin.status_code == 202, twin.text
    codes, strain = stored_trace(database_url, first.json()["id"])  # type: ignore[misc]
    twin_codes, twin_strain = stored_trace(database_url, twin.json()["id"])  # type: ignore[misc]
    assert codes == twin_codes == CODES
    np.testing.assert_array_equal(strain, twin_strain)
    assert np.abs(strain[0] - np.asarray(body["strain_microstrain"]["A1"])).max() < 0.01

    retry = client.post(path, content=orjson.dumps(as_float32_json(body)), headers=JSON)
    assert retry.status_code == 200, retry.text
    assert retry.json()["id"] == first.json()["id"]
    other = client.post(path, content=orjson.dumps(body), headers=JSON)
    assert other.status_code == 409  # the float64 decimals are other numbers
    assert count_rows(database_url) == (2, 2)


@pytest.mark.parametrize(
    ("change", "kind"),
    [
        (lambda b: b["strain_microstrain"].update(A1="not base64!"), "base64_f32le"),
        (lambda b: b["strain_microstrain"].update(A1="AAA="), "base64_f32le"),
        (lambda b: b["strain_microstrain"].update(A1=f32_b64([1.0, np.nan, 2.0])), "finite_number"),
        (lambda b: b["strain_microstrain"].update(A1=f32_b64([1.0, 2e6])), "less_than_equal"),
        (lambda b: b["strain_microstrain"].update(A1=[1.0, 2.0]), "string_type"),
        (lambda b: b.update(strain_encoding="json"), "list_type"),
        (lambda b: b.update(strain_encoding="f64"), "literal_error"),
    ],
)
def test_bad_base64_traces_are_422_naming_the_trace(
    client: Any, bridge: dict, change: Any, kind: str
) -> None:
    body = as_base64(passage_body("bad", MEASURED_AT, 20.0))
    change(body)
    response = client.post(f"/v1/bridges/{bridge['id']}/passages", content=orjson.dumps(body), headers=JSON)
    assert response.status_code == 422, response.text
    assert kind in {e["type"] for e in response.json()["errors"]}, response.json()["errors"]


@pytest.mark.parametrize("joint_check_max_samples", [1 << 18, 0])  # all traces at once; one by one
def test_every_bad_trace_is_named_in_trace_order(
    monkeypatch: pytest.MonkeyPatch, joint_check_max_samples: int
) -> None:
    monkeypatch.setattr(passage_schemas, "_JOINT_CHECK_MAX_SAMPLES", joint_check_max_samples)
    strain = {
        "A1": f32_b64([1.0, 2e6, 3.0]),
        "A2": "not base64!",
        "A3": f32_b64([1.0, 2.0, 3.0]),
        "B1": f32_b64([np.inf, 1.0, 1.0]),
        "B2": f32_b64([0.0, 0.0, -2e6]),
        "B3": f32_b64([4.0, 5.0, 6.0]),
    }
    arrays, errors = passage_schemas.traces_as_arrays(strain, "f32le-base64")
    assert [(e["loc"][2:], e["type"]) for e in errors] == [
        (["A1", 1], "less_than_equal"),
        (["A2"], "base64_f32le"),
        (["B1", 0], "finite_number"),
        (["B2", 2], "greater_than_equal"),
    ]
    assert list(arrays) == ["A3", "B3"]
    np.testing.assert_array_equal(arrays["B3"], [4.0, 5.0, 6.0])


def test_too_many_base64_samples_are_refused_before_decoding(make_client: ClientFactory) -> None:
    client = make_client(max_samples_per_trace=1000)
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    body = as_base64(passage_body("long", MEASURED_AT, 20.0, n_samples=1001))
    response = client.post(f"/v1/bridges/{bridge['id']}/passages", content=orjson.dumps(body), headers=JSON)
    assert response.status_code == 422
    assert response.json()["errors"][0]["type"] == "too_many_samples"


def test_gzip_bodies_are_accepted_in_either_encoding(client: Any, bridge: dict, database_url: str) -> None:
    path = f"/v1/bridges/{bridge['id']}/passages"
    plain = passage_body("gz1", MEASURED_AT, 20.0)
    compact = as_base64(passage_body("gz2", MEASURED_AT, 21.0))
    for body in (plain, compact):
        response = client.post(path, content=gzip.compress(orjson.dumps(body)), headers=GZIP_JSON)
        assert response.status_code == 202, response.text
    # Two gzip members, concatenated (RFC 1952), are one body.
    raw = orjson.dumps(passage_body("gz3", MEASURED_AT, 22.0))
    two = gzip.compress(raw[:1000]) + gzip.compress(raw[1000:])
    assert client.post(path, content=two, headers=GZIP_JSON).status_code == 202
    assert count_rows(database_url)[0] == 3


def test_limit_applies_after_decompression(make_client: ClientFactory, database_url: str) -> None:
    client = make_client(max_body_bytes=50_000)
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    raw = orjson.dumps(passage_body("big", MEASURED_AT, 20.0))
    packed = gzip.compress(raw)
    assert len(packed) < 50_000 < len(raw)
    response = client.post(f"/v1/bridges/{bridge['id']}/passages", content=packed, headers=GZIP_JSON)
    assert response.status_code == 413
    assert response.json()["limit_bytes"] == 50_000
    assert count_rows(database_url) == (0, 0)


@pytest.mark.parametrize(
    ("content", "coding", "status"),
    [
        (b"\x1f\x8b\x08\x00garbage", "gzip", 400),
        # Truncated; mtime=0 so that the bytes (and the test's id) are the same in every
        # process, which pytest-xdist requires of the collection.
        (gzip.compress(b'{"passage_id": "x"}' * 100, mtime=0)[:-12], "gzip", 400),
        (b"{}", "br", 415),
    ],
)
def test_bad_or_unknown_content_encoding(
    client: Any, bridge: dict, content: bytes, coding: str, status: int
) -> None:
    response = client.post(
        f"/v1/bridges/{bridge['id']}/passages",
        content=content,
        headers={"content-type": "application/json", "content-encoding": coding},
    )
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/problem+json"


def _bomb(n_bytes: int) -> bytes:
    packer = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    zeros = bytes(1 << 20)
    parts = [packer.compress(zeros) for _ in range(n_bytes >> 20)]
    return b"".join(parts) + packer.flush()


def test_gzip_bomb_costs_the_limit_in_memory_not_its_size() -> None:
    """1 GiB of zeros in ~1 MB of gzip, against a 1 MiB limit: 413, little memory, few reads."""
    limit = 1 << 20
    bomb = _bomb(1 << 30)
    assert len(bomb) < 2 << 20
    pieces = [bomb[i : i + 65_536] for i in range(0, len(bomb), 65_536)]
    pulled = 0
    received = bytearray()

    async def app(scope: Any, receive: Any, send: Any) -> None:
        while True:  # an application that keeps the whole body, as read_body does
            message = await receive()
            received.extend(message.get("body", b""))
            if not message.get("more_body"):
                break
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    async def receive() -> dict:
        nonlocal pulled
        pulled += 1
        last = pulled >= len(pieces)
        return {"type": "http.request", "body": pieces[pulled - 1], "more_body": not last}

    sent: list[dict] = []

    async def send(message: dict) -> None:
        sent.append(message)

    middleware = BodyLimitMiddleware(app, max_body_bytes=limit, max_batch_body_bytes=limit)
    scope = {"type": "http", "path": "/v1/bridges/1/passages", "headers": [(b"content-encoding", b"gzip")]}
    tracemalloc.start()
    try:
        asyncio.run(middleware(scope, receive, send))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sent[0]["status"] == 413
    assert len(received) <= limit
    assert pulled <= 3  # 1 MiB of zeros needs ~1 KB of deflate: the first piece already passes it
    assert peak < limit + 8 * INFLATE_CHUNK_BYTES + (1 << 20), peak
