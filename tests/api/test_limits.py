"""Limits in front of the application: concurrency, body values, traces, short records, OpenAPI."""

from __future__ import annotations

import asyncio
import sqlite3
from collections.abc import Callable

import httpx
import pytest
from fastapi import APIRouter, FastAPI
from fastapi.testclient import TestClient
from starlette.types import Receive, Scope, Send

from app.analysis.static_estimate import filter_span_samples
from app.api import passages as passages_api
from app.api.concurrency import ConcurrencyLimiter, ConcurrencyLimitMiddleware
from app.api.openapi import add_problem_responses
from app.api.problems import PROBLEM_JSON
from app.api.schemas import json_body
from app.api.schemas.bridges import MAX_SENSORS
from app.config import Settings, concurrency_limit
from app.main import create_app
from tests.api.conftest import ClientFactory
from tests.api.helpers import MEASURED_AT, count_rows
from tests.synthetic import F1_HZ, bridge_body, passage_body

# --- the concurrency limiter ---------------------------------------------------------------


class _HeldApp:
    """An ASGI app whose requests wait until `release` is set; counts who got in."""

    def __init__(self) -> None:
        self.release = asyncio.Event()
        self.entered = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        self.entered += 1
        if scope["path"] != "/healthz":
            await self.release.wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})


def test_the_limiter_queues_briefly_then_answers_503_with_retry_after() -> None:
    async def scenario() -> None:
        inner = _HeldApp()
        limiter = ConcurrencyLimiter(2, wait_s=0.3, max_waiting=1, retry_after_s=1)
        app = ConcurrencyLimitMiddleware(inner, limiter=limiter)
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
            held = [asyncio.create_task(client.get("/v1/bridges")) for _ in range(2)]
            await asyncio.sleep(0.05)
            assert (limiter.in_flight, inner.entered) == (2, 2)
            queued = asyncio.create_task(client.get("/v1/bridges"))
            await asyncio.sleep(0.05)
            assert limiter.waiting == 1 and limiter.saturated
            refused_now = await asyncio.wait_for(client.get("/v1/bridges"), 0.2)  # the queue is full
            assert refused_now.status_code == 503
            assert (await asyncio.wait_for(client.get("/healthz"), 0.2)).status_code == 200  # exempt
            refused_later = await asyncio.wait_for(queued, 1.0)  # waited 0.3 s, then refused
            for response in (refused_now, refused_later):
                assert response.status_code == 503
                assert response.headers["retry-after"] == "1"
                assert response.headers["content-type"] == PROBLEM_JSON
                assert "concurrent requests" in response.json()["detail"]
            inner.release.set()
            assert [r.status_code for r in await asyncio.gather(*held)] == [200, 200]
            assert (limiter.in_flight, limiter.waiting, limiter.refused) == (0, 0, 2)
            # A slot freed while waiting is taken: the queue is a queue, not only a refusal.
            inner.release.clear()
            first = asyncio.create_task(client.get("/a"))
            second = asyncio.create_task(client.get("/b"))
            third = asyncio.create_task(client.get("/c"))
            await asyncio.sleep(0.05)
            inner.release.set()
            assert [r.status_code for r in await asyncio.gather(first, second, third)] == [200] * 3

    asyncio.run(scenario())


def test_readyz_reports_load_and_answers_503_when_saturated(client: TestClient) -> None:
    ready = client.get("/readyz").json()
    limiter = client.app.state.limiter  # type: ignore[attr-defined]
    assert ready["limit"] == concurrency_limit(client.app.state.settings)  # type: ignore[attr-defined]
    assert ready["in_flight"] == 0 and ready["waiting"] == 0
    limiter.in_flight, limiter.waiting = limiter.limit, 3  # as when every slot is taken
    try:
        response = client.get("/readyz")
    finally:
        limiter.in_flight, limiter.waiting = 0, 0
    assert response.status_code == 503
    assert response.headers["content-type"] == PROBLEM_JSON
    assert "saturated" in response.json()["detail"] and response.json()["waiting"] == 3


def test_the_pools_are_sized_from_the_limit_and_the_worker_has_its_own(database_url: str) -> None:
    settings = Settings(database_url=database_url, max_concurrent_requests=24)
    app = create_app(settings)
    try:
        assert app.state.engine.pool.size() >= 24  # a request that got in always gets a connection
    finally:
        app.state.engine.dispose()


def test_a_database_503_says_the_outcome_is_unknown_and_a_retry_is_safe(sqlite_url: str) -> None:
    settings = Settings(database_url=sqlite_url, sqlite_busy_timeout_ms=100)
    holder = sqlite3.connect(sqlite_url.removeprefix("sqlite:///"), isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        with TestClient(create_app(settings), raise_server_exceptions=False) as client:
            response = client.post("/v1/bridges", json=bridge_body())
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert response.status_code == 503 and response.headers["retry-after"]
    detail = response.json()["detail"]
    assert "nothing was stored" not in detail
    assert "may or may not" in detail and "retrying the same request is always safe" in detail


# --- bodies bounded before parsing and validation ------------------------------------------


def test_a_body_with_too_many_values_is_refused_before_parsing(
    make_client: ClientFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    client = make_client(max_values_per_passage=10_000)
    bridge = client.post("/v1/bridges", json=bridge_body()).json()

    def no_parse(_body: bytes) -> None:
        raise AssertionError("parsed a body that the value bound refuses")

    monkeypatch.setattr(json_body, "parse_json", no_parse)
    raw = b'{"strain_microstrain": {"A3": [' + b"0," * 100_000 + b"0]}}"
    response = client.post(
        f"/v1/bridges/{bridge['id']}/passages", content=raw, headers={"content-type": "application/json"}
    )
    assert response.status_code == 413, response.text
    assert response.headers["content-type"] == PROBLEM_JSON
    assert response.json()["max_values"] == 10_000


def test_the_value_bound_counts_every_value() -> None:
    import orjson

    def values(node: object) -> int:
        if isinstance(node, dict):
            return 1 + sum(1 + values(v) for v in node.values())
        if isinstance(node, list):
            return 1 + sum(values(v) for v in node)
        return 1

    for document in (
        b"1",
        b"[]",
        b"[[],[[]],{}]",
        b'{"a":[1,2,{"b":[3]}],"c":{}}',
        b'["x,y", ":", 1]',
        b'{"":0,"":[0,[]]}',
        b"[[[[[[]]]]]]",
        orjson.dumps(passage_body("p", MEASURED_AT, 20.0, n_samples=30)),
    ):
        n_values = values(orjson.loads(document))
        assert json_body.count_json_values_bound(document) >= n_values, document
        # check_value_count skips the count for a body too short to exceed its limit:
        assert n_values <= len(document) // 2 + 1, document


def test_oversized_traces_are_refused_before_the_model_sees_them(
    client: TestClient, bridge: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    limit = client.app.state.settings.max_samples_per_trace  # type: ignore[attr-defined]

    def no_model(obj: object) -> object:
        raise AssertionError("validated an oversized passage sample by sample")

    monkeypatch.setattr(passages_api, "validate_passage", no_model)
    path = f"/v1/bridges/{bridge['id']}/passages"
    long = passage_body("long", MEASURED_AT, 20.0, n_samples=240)
    long["strain_microstrain"]["A3"] = [0.0] * (limit + 1)
    response = client.post(path, json=long)
    assert response.status_code == 422, response.text
    assert [e["type"] for e in response.json()["errors"]] == ["too_many_samples"]
    assert response.json()["errors"][0]["loc"] == ["body", "strain_microstrain", "A3"]

    many = passage_body("many", MEASURED_AT, 20.0, n_samples=240)
    many["strain_microstrain"] = {f"S{k}": [0.0] for k in range(MAX_SENSORS + 1)}
    response = client.post(path, json=many)
    assert response.status_code == 422 and response.json()["errors"][0]["type"] == "too_many_sensors"

    batch = client.post(f"{path}/batch", json={"passages": [long]})
    assert batch.status_code == 200
    assert batch.json()["results"][0]["problem"]["errors"][0]["type"] == "too_many_samples"


def test_a_batch_over_the_item_limit_is_refused_before_its_items_are_validated(
    make_client: ClientFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    client = make_client(max_batch_items=3)
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    monkeypatch.setattr(passages_api, "_validated_passage", lambda *_: pytest.fail("validated an item"))
    item = passage_body("b", MEASURED_AT, 20.0, n_samples=240)
    response = client.post(f"/v1/bridges/{bridge['id']}/passages/batch", json={"passages": [item] * 4})
    assert response.status_code == 422 and response.json()["max_batch_items"] == 3


# --- records shorter than the filter span --------------------------------------------------


def test_a_record_shorter_than_the_filter_span_is_refused_naming_the_minimum(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    minimum = filter_span_samples(1000.0, F1_HZ)
    assert minimum == 235  # 1000 Hz / 4.24 Hz = 235.8 samples, nearest odd count
    path = f"/v1/bridges/{bridge['id']}/passages"
    for n_samples in (1, minimum - 1):
        response = client.post(
            path, json=passage_body(f"short-{n_samples}", MEASURED_AT, 20.0, n_samples=n_samples)
        )
        assert response.status_code == 422, response.text
        errors = response.json()["errors"]
        assert {e["type"] for e in errors} == {"too_few_samples"}
        assert f"minimum of {minimum}" in errors[0]["msg"]
    batch = client.post(
        f"{path}/batch", json={"passages": [passage_body("bs", MEASURED_AT, 20.0, n_samples=10)]}
    )
    assert batch.json()["results"][0]["status_code"] == 422
    assert count_rows(database_url) == (0, 0)
    exact = client.post(path, json=passage_body("exact", MEASURED_AT, 20.0, n_samples=minimum))
    assert exact.status_code == 202, exact.text


def test_the_minimum_follows_the_sampling_rate(client: TestClient, bridge: dict) -> None:
    # At 50 Hz one period of 4.24 Hz is 11.8 samples: 11 (and a 12-sample record is taken).
    path = f"/v1/bridges/{bridge['id']}/passages"
    body = passage_body("slow-rate", MEASURED_AT, 20.0, n_samples=12)
    body["sampling_rate_hz"] = 50.0
    assert client.post(path, json=body).status_code == 202
    body = passage_body("slow-rate-short", MEASURED_AT, 20.0, n_samples=10)
    body["sampling_rate_hz"] = 50.0
    response = client.post(path, json=body)
    assert response.status_code == 422 and "minimum of 11" in response.json()["errors"][0]["msg"]


def test_the_passage_list_refuses_start_after_end(client: TestClient, bridge: dict) -> None:
    response = client.get(
        f"/v1/bridges/{bridge['id']}/passages",
        params={"start": "2026-12-02T00:00:00Z", "end": "2026-12-01T00:00:00Z"},
    )
    assert response.status_code == 422
    assert response.json()["errors"][0]["type"] == "period_order"


# --- OpenAPI ---------------------------------------------------------------------------------


def test_every_operation_declares_its_problem_documents(client: TestClient) -> None:
    document = client.get("/openapi.json").json()
    assert "ProblemDocument" in document["components"]["schemas"]
    baselines = document["paths"]["/v1/bridges/{bridge_id}/baselines"]["post"]
    assert "requestBody" in baselines
    for path, item in document["paths"].items():
        for method, operation in item.items():
            responses = operation["responses"]
            wanted = {"422", "500", "503"} | (
                {"400", "408", "413", "415"} if "requestBody" in operation else set()
            )
            assert wanted <= set(responses), (method, path, sorted(responses))
            for status, response in responses.items():
                if int(status) >= 400:
                    assert list(response["content"]) == [PROBLEM_JSON], (method, path, status)
            assert "Retry-After" in responses["503"]["headers"]
    ingest = document["paths"]["/v1/bridges/{bridge_id}/passages"]["post"]["responses"]
    assert {"404", "409"} <= set(ingest)


def test_a_route_added_later_gets_the_problem_responses_for_free() -> None:
    app = FastAPI()
    router = APIRouter()

    @router.get("/v1/alerts", responses={404: {}})
    def alerts() -> dict[str, str]:
        return {}

    app.include_router(router)
    document = add_problem_responses(app.openapi())
    responses = document["paths"]["/v1/alerts"]["get"]["responses"]
    assert {"404", "422", "500", "503"} <= set(responses)
    assert PROBLEM_JSON in responses["404"]["content"]


def test_traces_as_arrays_store_what_the_model_path_stored() -> None:
    # A retry of a passage stored before traces became arrays must still be a retry (same digest).
    from datetime import UTC, datetime

    from app.api.schemas.passages import PassageIn, validate_passage
    from app.services.ingestion import prepare_passage

    body = passage_body("same", MEASURED_AT, 20.0, n_samples=400, decimals=9, noise_microstrain=0.3)
    body["strain_microstrain"]["A1"][3] = 7  # an int sample, as JSON allows
    codes = list(body["strain_microstrain"])
    now = datetime(2026, 12, 1, 9, tzinfo=UTC)
    from_lists = prepare_passage(PassageIn.model_validate(body), codes, 65_536, now)
    from_arrays = prepare_passage(validate_passage(body), codes, 65_536, now)
    assert from_arrays.body_sha256 == from_lists.body_sha256
    assert from_arrays.traces_f32 == from_lists.traces_f32


# --- the split trace parser agrees with orjson ------------------------------------------------

SPLIT_CASES = [
    b'{"passage_id": "p", "strain_microstrain": {"A1": [1, 2.5, -3e2], "B2": []}, "lane": 1}',
    b'{"strain_microstrain":{}}',
    b'{ "strain_microstrain" :\n{ "A1" : [ 1 ,2 ] , "A2":[3]\t} }',
    b'{"strain_microstrain": {"A1": [1, "x", true]}}',  # not numbers: left as a list
    b'{"strain_microstrain": {"A1": [[1], [2]]}}',  # nested: falls back
    b'{"strain_microstrain": {"A1": [1]}, "strain_microstrain": {"B1": [2]}}',  # twice: orjson decides
    b'{"x": {"strain_microstrain": {"A1": [1]}}}',  # not at the top level
    b'{"x\\"strain_microstrain": {"A1": [1]}}',  # inside a key
    # Inside a key, and the real key spelt with an escape: the traces are not the real key's.
    b'{"x\\"strain_microstrain": {"A1": [1]}, "strain\\u005fmicrostrain": {}}',
    b'{"s": "\\"strain_microstrain\\": {\\"A1\\": [1]}"}',  # inside a string
    b'{"strain_microstrain": {"A\\u0031": [1]}}',  # an escaped code
    b'{"strain_microstrain": {"A1": [1, 2]}, "k": [1]',  # malformed: refused like orjson
    b'{"strain_microstrain": {"A1": [1, NaN]}}',
    b'{"strain_microstrain": {"A1": [1\x0c]}}',  # form feed is not JSON whitespace
    b'{"strain_microstrain": {"A1": [1] \x0c}}',
    b'[{"strain_microstrain": {"A1": [1]}}]',
]


def _plain(value: object) -> object:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _orjson_and_parser(parse: Callable[[bytes], object], raw: bytes) -> tuple[object, object]:
    """(orjson's reading of `raw`, `parse`'s as plain Python), each "error" when it refuses."""
    import orjson

    from app.errors import ProblemError

    try:
        expected: object = orjson.loads(raw)
    except orjson.JSONDecodeError:
        expected = "error"
    try:
        got: object = _plain(parse(raw))
    except ProblemError:
        got = "error"
    return expected, got


@pytest.mark.parametrize("raw", SPLIT_CASES)
def test_the_split_trace_parser_gives_what_orjson_gives(raw: bytes) -> None:
    expected, got = _orjson_and_parser(json_body.parse_passage_json, raw)
    assert got == expected
    assert type(got) is type(expected)


def test_the_split_trace_parser_turns_each_trace_into_an_array() -> None:
    import numpy as np
    import orjson

    body = passage_body("arr", MEASURED_AT, 20.0, n_samples=300, decimals=9)
    parsed = json_body.parse_passage_json(orjson.dumps(body))
    assert all(
        isinstance(v, np.ndarray) and v.dtype == np.float64 for v in parsed["strain_microstrain"].values()
    )
    assert _plain(parsed) == body


@pytest.mark.parametrize(
    ("trace", "is_array"),
    [
        (b"[1, -2.5, 3e2, 4E-1, 0]", True),  # numbers only: an array, by the byte scan
        (b"[1.5, true]", False),  # a boolean is no number, though True == 1.0 in Python
        (b"[false]", False),
        (b"[1, null]", False),
        (b'[1, "2"]', False),
    ],
)
def test_a_trace_becomes_an_array_only_if_it_holds_numbers_only(trace: bytes, is_array: bool) -> None:
    import numpy as np
    import orjson

    parsed = json_body.parse_passage_json(b'{"strain_microstrain": {"A1": %s}}' % trace)
    series = parsed["strain_microstrain"]["A1"]
    assert isinstance(series, np.ndarray) is is_array
    if not is_array:  # left as parsed, for the validation to name the bad sample
        assert [type(v) for v in series] == [type(v) for v in orjson.loads(trace)]


def test_the_split_trace_parser_agrees_with_orjson_on_generated_bodies() -> None:
    import json

    import orjson
    from hypothesis import given, settings
    from hypothesis import strategies as st

    scalars = (
        st.none()
        | st.booleans()
        | st.integers(-(2**40), 2**40)
        | st.floats(allow_nan=False, allow_infinity=False)
        | st.text(max_size=6)
    )
    values = st.recursive(
        scalars,
        lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
        max_leaves=8,
    )
    codes = st.sampled_from(["A1", "B2", "c.3", "A 1", "Ä", 'q"', "strain_microstrain"]) | st.text(max_size=5)
    traces = st.lists(st.integers(-1000, 1000) | st.floats(-1e6, 1e6), max_size=6) | values
    bodies = st.dictionaries(
        st.sampled_from(["passage_id", "lane", "x"]) | st.text(max_size=5), values, max_size=3
    ).flatmap(
        lambda rest: st.dictionaries(codes, traces, max_size=4).map(
            lambda strain: rest | {"strain_microstrain": strain}
        )
    )

    @settings(max_examples=300, deadline=None)
    @given(body=bodies, indent=st.sampled_from([None, 1]))
    def check(body: dict, indent: int | None) -> None:
        raw = json.dumps(body, indent=indent).encode()
        assert _plain(json_body.parse_passage_json(raw)) == orjson.loads(raw)

    check()


BATCH_SPLIT_CASES = [
    b'{"passages": [{"passage_id": "a", "strain_microstrain": {"A1": [1, 2]}}, '
    b'{"passage_id": "b", "strain_microstrain": {"A1": [3], "B2": []}}]}',
    b'{"passages": [{"strain_microstrain": {}}, 7, "x", {"lane": 1}, {"strain_microstrain": {"A1": [1]}}]}',
    b'{"passages": [{"strain_microstrain": {"A1": [1]}, "strain_microstrain": {"A1": [2]}}]}',  # twice
    # A key inside a key's text, and the real key spelt with an escape, in one item.
    b'{"passages": [{"q\\"strain_microstrain": {"A1": [1]}, "strain\\u005fmicrostrain": {"A1": [2]}}]}',
    b'{"passages": [{"x": {"strain_microstrain": {"A1": [1]}}}]}',  # nested in an item
    b'{"passages": [], "strain_microstrain": {"A1": [1]}}',  # beside the items
    b'{"passages": {"strain_microstrain": {"A1": [1]}}}',  # not a list
    b'[{"strain_microstrain": {"A1": [1]}}]',
    b'{"passages": [{"strain_microstrain": {"A1": [1, 2]}}]',  # malformed
    b'{"passages": [{"strain_microstrain": {"strain_microstrain": [1]}}]}',  # the key as a code
]


@pytest.mark.parametrize("raw", BATCH_SPLIT_CASES + SPLIT_CASES)
def test_the_batch_parser_gives_what_orjson_gives(raw: bytes) -> None:
    expected, got = _orjson_and_parser(json_body.parse_batch_json, raw)
    assert got == expected


def test_the_batch_parser_turns_every_items_traces_into_arrays() -> None:
    import numpy as np
    import orjson

    body = {
        "passages": [
            passage_body(f"arr-{k}", MEASURED_AT, 20.0 + k, n_samples=200, decimals=9) for k in range(3)
        ]
    }
    parsed = json_body.parse_batch_json(orjson.dumps(body))
    traces = [v for item in parsed["passages"] for v in item["strain_microstrain"].values()]
    assert traces and all(isinstance(v, np.ndarray) and v.dtype == np.float64 for v in traces)
    assert _plain(parsed) == body


def test_the_batch_parser_needs_a_fraction_of_the_memory_of_a_whole_parse() -> None:
    """Traced peak while parsing a 4 MiB batch: about 14x the body parsed whole (a Python float
    and its list slot per sample), under 1.5x split (float64 arrays, one trace as floats)."""
    import tracemalloc

    import orjson

    body = orjson.dumps(
        {
            "passages": [
                passage_body(f"m-{k}", MEASURED_AT, 20.0 + k, n_samples=4000, decimals=15, seed=k)
                for k in range(4)
            ]
        }
    )
    peaks = {}
    for parse in (json_body.parse_json, json_body.parse_batch_json):
        tracemalloc.start()
        try:
            parsed = parse(body)
            peaks[parse.__name__] = tracemalloc.get_traced_memory()[1] / len(body)
        finally:
            tracemalloc.stop()
        del parsed
    assert peaks["parse_json"] > 4.0
    assert peaks["parse_batch_json"] < 1.5, peaks


def test_the_batch_parser_agrees_with_orjson_on_generated_batches() -> None:
    import json

    import orjson
    from hypothesis import given, settings
    from hypothesis import strategies as st

    scalars = st.none() | st.booleans() | st.integers(-(2**40), 2**40) | st.text(max_size=6)
    values = st.recursive(
        scalars,
        lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
        max_leaves=6,
    )
    codes = st.sampled_from(["A1", "B2", 'q"', "strain_microstrain"]) | st.text(max_size=4)
    traces = st.lists(st.integers(-1000, 1000) | st.floats(-1e6, 1e6), max_size=4) | values
    items = st.dictionaries(
        st.sampled_from(["passage_id", "strain_microstrain", "x"]) | st.text(max_size=4),
        st.dictionaries(codes, traces, max_size=3) | values,
        max_size=3,
    )
    batches = st.dictionaries(
        st.sampled_from(["passages", "strain_microstrain"]), st.lists(items | values, max_size=4) | values
    )

    @settings(max_examples=300, deadline=None)
    @given(body=batches, indent=st.sampled_from([None, 1]))
    def check(body: dict, indent: int | None) -> None:
        raw = json.dumps(body, indent=indent).encode()
        assert _plain(json_body.parse_batch_json(raw)) == orjson.loads(raw)

    check()


def test_lowering_the_api_priority_reaches_every_thread_and_the_threads_started_later() -> None:
    """In a child interpreter (a nice value cannot be taken back without privileges)."""
    import subprocess
    import sys

    script = """
import os, threading
from app.main import lower_own_priority
base = os.getpriority(os.PRIO_PROCESS, 0)
ready, done, tids = threading.Event(), threading.Event(), []
def park():
    tids.append(threading.get_native_id()); ready.set(); done.wait()
before = threading.Thread(target=park); before.start(); ready.wait()
lower_own_priority(3)
ready.clear(); after = threading.Thread(target=park); after.start(); ready.wait()
print(base, *(os.getpriority(os.PRIO_PROCESS, t) for t in [threading.get_native_id(), *tids]))
done.set()
"""
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    base, *nices = map(int, out.stdout.split())
    assert nices == [min(19, base + 3)] * 3


def test_the_default_limit_is_smaller_on_sqlite_whose_write_lock_the_worker_shares() -> None:
    assert concurrency_limit(Settings(database_url="sqlite:///x.sqlite3")) == 4
    assert concurrency_limit(Settings(database_url="postgresql+psycopg://h/db")) == 16
    assert concurrency_limit(Settings(database_url="sqlite:///x.sqlite3", max_concurrent_requests=9)) == 9
    # Beside the embedded worker, PostgreSQL's default follows the cores (backends take them).
    from app.config import usable_cores

    pg = Settings(database_url="postgresql+psycopg://h/db")
    assert concurrency_limit(pg, embedded_worker=True) == min(16, 2 * usable_cores() + 2)
    assert concurrency_limit(Settings(database_url="sqlite:///x.sqlite3"), embedded_worker=True) == 4
    assert concurrency_limit(pg.model_copy(update={"max_concurrent_requests": 9}), embedded_worker=True) == 9


def test_a_nested_array_of_equal_rows_is_left_for_the_validation() -> None:
    # np.array would make it a 2-D array of floats; it must stay the list the validation refuses.
    import numpy as np

    from app.api.schemas.json_body import _numbers_as_array

    nested = [[1.0], [2.5]]
    assert _numbers_as_array(nested, b"[[1.0],[2.5]]") is nested
    assert _numbers_as_array([[1.0], [2.0, 3.0]], b"[[1.0],[2.0,3.0]]") == [[1.0], [2.0, 3.0]]
    flat = _numbers_as_array([1, 2.5, -3e2], b"[1, 2.5, -3e2]")
    assert isinstance(flat, np.ndarray) and flat.dtype == np.float64 and flat.tolist() == [1.0, 2.5, -300.0]
