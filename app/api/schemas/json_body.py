"""Reading a JSON request body ourselves: content type, strict JSON, clear problems.

FastAPI's default body path (``json.loads`` + pydantic on Python objects) is about three times
slower on a 15 x 2,000-sample passage than orjson, accepts ``NaN``/``Infinity`` and turns
``1e400`` into ``inf``. orjson refuses all three; here each refusal becomes a problem that says
what was wrong, and the parsed object goes to the resource's pydantic model.
"""

from __future__ import annotations

import re
import secrets
from collections.abc import Callable
from typing import Annotated, Any

import numpy as np
import orjson
from fastapi import Depends, Request

from app.errors import InvalidInput, MalformedJson, PayloadTooLarge, UnsupportedMediaType, field_error

_JSON_MEDIA_TYPE = re.compile(r"^application/(?:[A-Za-z0-9.+-]+\+)?json$")
_NON_FINITE_TOKENS = ("NaN", "Infinity", "-Infinity", "+Infinity", "-NaN")
_CHAR_POSITION = re.compile(r"\(char (\d+)\)")


def require_json_content_type(request: Request) -> None:
    """415 unless the body is ``application/json`` or ``application/*+json``."""
    raw = request.headers.get("content-type", "")
    media_type = raw.split(";", 1)[0].strip().lower()
    if not _JSON_MEDIA_TYPE.match(media_type):
        shown = media_type[:64] or "none"
        raise UnsupportedMediaType(
            f"Content-Type {shown!r} is not accepted; send application/json.",
            accepted=["application/json", "application/*+json"],
        )


def parse_json(body: bytes | bytearray) -> Any:
    """Strict JSON (RFC 8259) to Python objects, or a problem saying what is wrong where.

    Raises
    ------
    InvalidInput
        A number that is not finite: ``NaN``/``Infinity`` tokens or one that overflows a double.
    MalformedJson
        Anything else that is not JSON (including nesting over 1024 levels and bad UTF-8).
    """
    if not body.strip():
        raise MalformedJson("The request body is empty; a JSON document is required.")
    try:
        return orjson.loads(body)
    except orjson.JSONDecodeError as exc:
        message = str(exc)
        found = _CHAR_POSITION.search(message)
        position = int(found.group(1)) if found else -1
        if "infinity when parsed" in message or _non_finite_token_at(body, position):
            raise InvalidInput(
                "Every number must be finite: NaN, Infinity and numbers beyond the double range "
                f"are refused (at character {position}).",
                errors=[field_error(["body"], "non-finite number", "finite_number")],
            ) from exc
        raise MalformedJson(f"The body is not valid JSON: {_without_input(message)}.") from exc


def _non_finite_token_at(body: bytes | bytearray, position: int) -> bool:
    # orjson counts characters, not bytes: look in the decoded text.
    if position < 0:
        return False
    text = body.decode("utf-8", errors="replace")
    return text[max(position - 1, 0) : position + 9].lstrip(":, [").startswith(_NON_FINITE_TOKENS)


def _without_input(message: str) -> str:
    # orjson's message names the position, never the input; keep it short anyway.
    return message[:200]


#: Values beyond the samples a body may hold: scalars, keys and the batch's structure.
STRUCTURE_SLACK = 65_536
_STRUCTURAL = (b",", b":", b"[", b"{")


def count_json_values_bound(body: bytes | bytearray) -> int:
    """An upper bound on the number of values orjson would build from `body`, without parsing.

    Every value is the root, the first member of an array or object, or follows a ``,`` or a
    ``:``; so values <= 1 + (number of ``[`` and ``{``) + (number of ``,`` and ``:``). Commas
    inside strings count too, which only makes the bound larger. Four ``bytes.count`` passes:
    about 10 ms for 16 MiB, against about a second to parse and validate it.
    """
    return 1 + sum(body.count(token) for token in _STRUCTURAL)


def check_value_count(body: bytes | bytearray, max_values: int) -> None:
    """`PayloadTooLarge` when `body` may hold more than ``max_values`` (+ slack) JSON values.

    A parsed float costs about 32 bytes (the object and its list slot) against 2 to 20 bytes
    of JSON, so the memory of parsing is bounded by the number of values, not by the bytes.
    """
    limit = max_values + STRUCTURE_SLACK
    # Values are separated by one byte at least, so a body of n bytes holds at most n // 2 + 1:
    # most bodies are too short to need the four counting passes over them.
    if len(body) // 2 + 1 <= limit:
        return
    bound = count_json_values_bound(body)
    if bound > limit:
        raise PayloadTooLarge(
            f"The body holds more than {limit} JSON values (counted by separators before parsing); "
            f"the limit is {max_values} samples in all traces.",
            max_values=max_values,
        )


async def read_body(request: Request) -> bytearray:
    """The raw body, streamed into one buffer (``request.body()`` keeps the chunks and a joined
    copy, twice the body at its peak; the buffer here is not cached on the request either, so it
    is freed once parsed)."""
    buffer = bytearray()
    async for chunk in request.stream():
        buffer += chunk
    return buffer


async def _read_json(request: Request, max_values: int) -> Any:
    require_json_content_type(request)
    body = await read_body(request)
    check_value_count(body, max_values)
    return parse_json(body)


_WS = rb"[ \t\n\r]*"
_STRAIN_KEY = b'"strain_microstrain"'
_OBJECT_OPEN = re.compile(_WS + rb":" + _WS + rb"\{")
_OBJECT_CLOSE = re.compile(_WS + rb"\}")
_TRACE_MEMBER = re.compile(_WS + rb'"([A-Za-z0-9_.-]{1,64})"' + _WS + rb":" + _WS + rb"\[")
_AFTER_TRACE = re.compile(_WS + rb"([,}])")


def parse_passage_json(body: bytes | bytearray) -> Any:
    """A passage body parsed with its traces as float64 arrays, one trace at a time.

    orjson builds a whole document at once: a copy of the input, its value tape and then a
    Python float per sample (about 32 bytes each), about 5 times the body at its peak. Here the
    ``strain_microstrain`` object is located in the raw bytes and each trace is parsed (by
    orjson, so as strictly) and turned into an array before the next; the other fields are parsed
    with the traces object replaced by a marker string. The peak is then the body plus one trace.

    Anything unusual (the key twice, a code with an escape, nested arrays, a key inside another
    object...) falls back to `parse_json` of the whole body, whose result and errors are the
    reference: this function returns the same values or falls back (tested on generated bodies).
    """
    split = _parse_with_split_traces(body, _root_as_item)
    return parse_json(body) if split is None else split


def parse_batch_json(body: bytes | bytearray) -> Any:
    """A batch body ``{"passages": [...]}`` parsed as `parse_passage_json` parses one passage.

    Every item's ``strain_microstrain`` object is located in the raw bytes and parsed trace by
    trace into arrays; the rest of the batch (the items' scalar fields) is parsed once with each
    traces object replaced by a marker, and each marker must be found again as an item's
    ``strain_microstrain``, in order, or the whole body falls back to `parse_json`. Parsed whole,
    a batch cost about 5 times its body; split, about the body plus its samples as float64.
    """
    split = _parse_with_split_traces(body, _batch_items)
    return parse_json(body) if split is None else split


def _root_as_item(rest: Any) -> list[dict[str, Any]] | None:
    return [rest] if isinstance(rest, dict) else None


def _batch_items(rest: Any) -> list[dict[str, Any]] | None:
    items = rest.get("passages") if isinstance(rest, dict) else None
    return [item for item in items if isinstance(item, dict)] if isinstance(items, list) else None


#: The bytes a JSON array of numbers is written with; ``true``, ``false``, ``null`` and strings
#: need others (``t``, ``a``, ``n``, ``"``), so an array spelt with these alone holds only numbers
#: or nested arrays of them.
_NUMBER_ARRAY_BYTES = b"0123456789.eE+-,[] \t\n\r"


def _numbers_as_array(series: Any, text: bytes | memoryview) -> Any:
    """`series` (orjson's parse of `text`) as a float64 array if it is a flat list of numbers.

    JSON writes numbers with these bytes alone, so a C-level scan of the raw bytes
    (``bytes.translate``) tells whether the array holds anything else (a boolean, a null, a
    string, an object) without a per-element type check (``set(map(type, ...))``, nearly as
    costly as the parse itself); a nested list fails the conversion or converts to more than one
    dimension. Anything not a flat list of numbers is left for the validation to name.
    """
    if not isinstance(series, list) or bytes(text).translate(None, _NUMBER_ARRAY_BYTES):
        return series
    try:
        # np.array over a flat list of floats beats fromiter (its per-item iterator protocol).
        array = np.array(series, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return series  # a ragged nested array
    return array if array.ndim == 1 else series  # a nested array of equal rows


def _parse_with_split_traces(
    body: bytes | bytearray, items_of: Callable[[Any], list[dict[str, Any]] | None]
) -> Any:
    """`body` parsed with every ``strain_microstrain`` object split out, or None (fall back).

    `items_of` names the objects of the parsed rest that may hold traces (the root, or the
    batch's items); each split-out object must come back as one of theirs, in byte order.
    """
    key_at = body.find(_STRAIN_KEY)
    if key_at < 0:
        return None
    # A marker no body can hold by chance: a client cannot make its own text pass for traces.
    marker = secrets.token_hex(16)
    segments: list[bytes] = []
    split: list[dict[str, Any]] = []
    view = memoryview(body)
    try:
        position = 0
        while key_at >= 0:
            found = _traces_after_key(body, view, key_at + len(_STRAIN_KEY))
            if found is None:
                return None
            traces, object_start, object_end = found
            segments += [bytes(view[position:object_start]), b'"%s-%d"' % (marker.encode(), len(split))]
            split.append(traces)
            position = object_end
            key_at = body.find(_STRAIN_KEY, position)
        segments.append(bytes(view[position:]))
    finally:
        view.release()
    # Counted once the traces are split, not first: base64 traces (strings) end the split at
    # their first member, and a body holding them needs no scan past its key.
    if len(split) != body.count(_STRAIN_KEY):
        return None  # a key inside a traces object: rare, left to the whole parse
    try:
        rest = orjson.loads(b"".join(segments))
    except orjson.JSONDecodeError:
        return None
    items = items_of(rest)
    if items is None:
        return None
    n_found = 0
    for item in items:
        if n_found < len(split) and item.get("strain_microstrain") == f"{marker}-{n_found}":
            item["strain_microstrain"] = split[n_found]
            n_found += 1
    return rest if n_found == len(split) else None


def _traces_after_key(
    body: bytes | bytearray, view: memoryview, after_key: int
) -> tuple[dict[str, Any], int, int] | None:
    """The traces object that follows a ``"strain_microstrain"`` key ending at `after_key`,
    parsed trace by trace: (traces, start, end) of the object in `body`, or None."""
    opened = _OBJECT_OPEN.match(body, after_key)
    if opened is None:
        return None
    object_start = opened.end() - 1
    traces: dict[str, Any] = {}
    position = opened.end()
    closed = _OBJECT_CLOSE.match(body, position)
    if closed is not None:
        return traces, object_start, closed.end()
    while True:
        member = _TRACE_MEMBER.match(body, position)
        if member is None:
            return None
        code = member.group(1).decode("ascii")
        array_start = member.end() - 1
        array_end = body.find(b"]", array_start)
        if code in traces or array_end < 0:
            return None
        try:
            text = view[array_start : array_end + 1]
            traces[code] = _numbers_as_array(orjson.loads(text), text)
        except orjson.JSONDecodeError:
            return None
        after = _AFTER_TRACE.match(body, array_end + 1)
        if after is None:
            return None
        position = after.end()
        if after.group(1) == b"}":
            return traces, object_start, position


async def read_passage_json_body(request: Request) -> Any:
    """As `read_json_body`, traces parsed into float64 arrays one at a time (`parse_passage_json`)."""
    require_json_content_type(request)
    body = await read_body(request)
    check_value_count(body, request.app.state.settings.max_values_per_passage)
    return parse_passage_json(body)


async def read_json_body(request: Request) -> Any:
    """The parsed JSON body of a request (content type, then a bound on its values, checked first)."""
    return await _read_json(request, request.app.state.settings.max_values_per_passage)


async def read_batch_json_body(request: Request) -> Any:
    """As `read_json_body` with the batch's bound on values, its items' traces parsed into
    float64 arrays one at a time (`parse_batch_json`)."""
    require_json_content_type(request)
    body = await read_body(request)
    check_value_count(body, request.app.state.settings.max_values_per_batch)
    return parse_batch_json(body)


JsonBody = Annotated[Any, Depends(read_json_body)]
BatchJsonBody = Annotated[Any, Depends(read_batch_json_body)]
PassageJsonBody = Annotated[Any, Depends(read_passage_json_body)]
