"""Every bad input gets a problem document naming the field, echoes nothing, stores nothing."""

from __future__ import annotations

import json
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

import pytest
from fastapi.testclient import TestClient

from app.api.problems import PROBLEM_JSON
from tests.api.conftest import ClientFactory
from tests.api.helpers import MEASURED_AT, count_rows
from tests.synthetic import bridge_body, passage_body

#: Planted in every trace: it must never come back in a problem document.
MARKER = 123.456789


def good_body() -> dict:
    body = passage_body("truck-1", MEASURED_AT, 22.4)
    for series in body["strain_microstrain"].values():
        series[7] = MARKER
    return body


def edit(**changes: object) -> Callable[[dict], dict]:
    return lambda body: body | changes


def edit_trace(code: str, change: Callable[[list], list]) -> Callable[[dict], dict]:
    def apply(body: dict) -> dict:
        body["strain_microstrain"][code] = change(body["strain_microstrain"][code])
        return body

    return apply


def drop(field: str) -> Callable[[dict], dict]:
    return lambda body: {k: v for k, v in body.items() if k != field}


def set_sample(code: str, value: object) -> Callable[[dict], dict]:
    return edit_trace(code, lambda s: s[:5] + [value] + s[6:])


def in_the_future(body: dict) -> dict:
    """Ten minutes ahead of the moment the body is sent (twice the 300 s the service allows); a
    time taken at import was past once the test ran more than 5 minutes after collection."""
    return body | {"measured_at": (datetime.now(UTC) + timedelta(minutes=10)).isoformat()}


# (case, edit of a good body, expected status, a location part that must be named)
JSON_CASES: list[tuple[str, Callable[[dict], dict], int, str | int]] = [
    ("string in trace", set_sample("A1", "1.5"), 422, 5),
    ("null in trace", set_sample("A2", None), 422, 5),
    ("bool in trace", set_sample("A3", True), 422, 5),
    ("list in trace", set_sample("A4", [1.0]), 422, 5),
    # Rows of equal length would convert to a 2-D array: refused as numbers, as a list of lists.
    ("trace of one-sample lists", edit_trace("B3", lambda s: [[v] for v in s]), 422, 0),
    ("strain beyond 1e6 microstrain", set_sample("A5", 2e6), 422, 5),
    ("strain overflowing float32", set_sample("B1", 1e39), 422, 5),
    ("trace not a list", edit_trace("B2", lambda s: 1.0), 422, "B2"),
    ("unequal lengths", edit_trace("B3", lambda s: s[:-1]), 422, "B3"),
    ("zero length", edit_trace("B4", lambda s: []), 422, "B4"),
    (
        "unknown sensor code",
        lambda b: b | {"strain_microstrain": b["strain_microstrain"] | {"Z9": [0.0] * 1443}},
        422,
        "Z9",
    ),
    ("no sensor", edit(strain_microstrain={}), 422, "strain_microstrain"),
    ("only unknown sensors", edit(strain_microstrain={"Z1": [0.0] * 10}), 422, "Z1"),
    ("bad sensor code", edit(strain_microstrain={"A 1": [0.0] * 10}), 422, "strain_microstrain"),
    ("spacings not weights - 1", edit(axle_spacings_m=[3.6, 6.1, 1.3]), 422, "axle_spacings_m"),
    ("zero speed", edit(speed_m_s=0), 422, "speed_m_s"),
    ("negative speed", edit(speed_m_s=-22.4), 422, "speed_m_s"),
    ("speed over 60 m/s", edit(speed_m_s=61.0), 422, "speed_m_s"),
    ("speed as string", edit(speed_m_s="22.4"), 422, "speed_m_s"),
    ("zero axle weight", edit(axle_weights_kn=[49.9, 0.0, 78.0, 78.0, 78.0]), 422, "axle_weights_kn"),
    (
        "axle weight over 300 kN",
        edit(axle_weights_kn=[49.9, 301.0, 78.0, 78.0, 78.0]),
        422,
        "axle_weights_kn",
    ),
    ("no axles", edit(axle_weights_kn=[], axle_spacings_m=[]), 422, "axle_weights_kn"),
    ("21 axles", edit(axle_weights_kn=[50.0] * 21, axle_spacings_m=[1.3] * 20), 422, "axle_weights_kn"),
    ("zero spacing", edit(axle_spacings_m=[3.6, 0.0, 1.3, 1.3]), 422, "axle_spacings_m"),
    ("spacing over 30 m", edit(axle_spacings_m=[3.6, 31.0, 1.3, 1.3]), 422, "axle_spacings_m"),
    ("zero sampling rate", edit(sampling_rate_hz=0), 422, "sampling_rate_hz"),
    ("sampling rate 5 Hz", edit(sampling_rate_hz=5.0), 422, "sampling_rate_hz"),
    ("sampling rate 200 kHz", edit(sampling_rate_hz=200_000.0), 422, "sampling_rate_hz"),
    ("temperature -70 C", edit(temperature_c=-70.0), 422, "temperature_c"),
    ("temperature 90 C", edit(temperature_c=90.0), 422, "temperature_c"),
    ("lane as string", edit(lane="1"), 422, "lane"),
    ("lane fractional", edit(lane=1.5), 422, "lane"),
    ("multiple_presence as string", edit(multiple_presence="true"), 422, "multiple_presence"),
    ("measured_at in the future", in_the_future, 422, "measured_at"),
    ("measured_at without zone", edit(measured_at="2026-12-01T08:15:02.120"), 422, "measured_at"),
    ("measured_at not a time", edit(measured_at="yesterday"), 422, "measured_at"),
    ("measured_at as number", edit(measured_at=1764576902), 422, "measured_at"),
    ("passage_id empty", edit(passage_id=""), 422, "passage_id"),
    ("passage_id with space", edit(passage_id="truck 1"), 422, "passage_id"),
    ("passage_id too long", edit(passage_id="x" * 201), 422, "passage_id"),
    ("passage_id as number", edit(passage_id=17), 422, "passage_id"),
    ("unknown field", edit(colour="red"), 422, "colour"),
    ("missing speed", drop("speed_m_s"), 422, "speed_m_s"),
    ("missing traces", drop("strain_microstrain"), 422, "strain_microstrain"),
]

RAW_CASES: list[tuple[str, bytes, int]] = [
    ("NaN token", b'{"strain_microstrain": {"A1": [1.0, NaN]}}', 422),
    ("Infinity token", b'{"strain_microstrain": {"A1": [Infinity]}}', 422),
    ("-Infinity token", b'{"strain_microstrain": {"A1": [1.0,-Infinity]}}', 422),
    ("number over the double range", b'{"speed_m_s": 1e400}', 422),
    ("truncated JSON", b'{"passage_id": "x", ', 400),
    ("empty body", b"", 400),
    ("not UTF-8", b'{"passage_id": "\xff\xfe"}', 400),
    ("trailing garbage", b"{} {}", 400),
    ("top-level array", b"[]", 422),
    ("top-level number", b"42", 422),
    ("top-level string", b'"passage"', 422),
    ("empty object", b"{}", 422),
]


def assert_problem(response, status: int, case: str) -> dict:  # type: ignore[no-untyped-def]
    assert response.status_code == status, (case, response.status_code, response.text[:500])
    assert response.headers["content-type"] == PROBLEM_JSON, case
    problem = response.json()
    assert problem["status"] == status and problem["title"] and problem["detail"], case
    assert str(MARKER) not in response.text, case
    assert len(response.content) < 20_000, case
    for err in problem.get("errors", []):
        assert set(err) == {"loc", "msg", "type"}, case
    return problem


def test_bad_passages_are_refused_with_the_field_named_and_nothing_stored(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    path = f"/v1/bridges/{bridge['id']}/passages"
    for case, change, status, loc_part in JSON_CASES:
        response = client.post(
            path,
            content=json.dumps(change(good_body())).encode(),
            headers={"content-type": "application/json"},
        )
        problem = assert_problem(response, status, case)
        assert any(loc_part in err["loc"] for err in problem["errors"]), (case, problem["errors"])
    assert count_rows(database_url) == (0, 0)


def test_unknown_sensor_codes_are_named_in_the_detail(client: TestClient, bridge: dict) -> None:
    body = good_body()
    body["strain_microstrain"]["Q7"] = body["strain_microstrain"]["A1"]
    problem = client.post(f"/v1/bridges/{bridge['id']}/passages", json=body).json()
    assert "Q7" in problem["detail"]


def test_malformed_and_non_finite_json_is_refused(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    path = f"/v1/bridges/{bridge['id']}/passages"
    for case, raw, status in RAW_CASES:
        response = client.post(path, content=raw, headers={"content-type": "application/json"})
        problem = assert_problem(response, status, case)
        if "NaN" in case or "Infinity" in case or "double" in case:
            assert "finite" in problem["detail"], case
    assert count_rows(database_url) == (0, 0)


def test_nan_in_a_real_trace_is_refused(client: TestClient, bridge: dict, database_url: str) -> None:
    raw = json.dumps(good_body()).replace(str(MARKER), "NaN", 1).encode()
    assert b"NaN" in raw
    response = client.post(
        f"/v1/bridges/{bridge['id']}/passages", content=raw, headers={"content-type": "application/json"}
    )
    assert_problem(response, 422, "NaN in trace")
    assert count_rows(database_url) == (0, 0)


def test_trace_over_the_sample_limit_is_422(make_client: ClientFactory, database_url: str) -> None:
    client = make_client(max_samples_per_trace=1000)
    bridge = client.post("/v1/bridges", json=bridge_body()).json()
    response = client.post(f"/v1/bridges/{bridge['id']}/passages", json=good_body())
    problem = assert_problem(response, 422, "too many samples")
    assert {err["type"] for err in problem["errors"]} == {"too_many_samples"}
    assert count_rows(database_url) == (0, 0)


def test_wrong_content_type_is_415_and_unknown_bridge_404(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    raw = json.dumps(good_body()).encode()
    path = f"/v1/bridges/{bridge['id']}/passages"
    for content_type in ("text/plain", "application/xml", "multipart/form-data; boundary=x", "jsonp"):
        assert_problem(
            client.post(path, content=raw, headers={"content-type": content_type}), 415, content_type
        )
    assert_problem(
        client.post("/v1/bridges/4242/passages", content=raw, headers={"content-type": "application/json"}),
        404,
        "unknown bridge",
    )
    assert_problem(
        client.post("/v1/bridges/0/passages", content=raw, headers={"content-type": "application/json"}),
        422,
        "bridge id 0",
    )
    assert count_rows(database_url) == (0, 0)


@pytest.mark.parametrize("raw_id", ["0", "2147483648", "abc", "99999999999999999999"])
def test_a_bridge_id_out_of_bridgeid_is_fastapis_422(client: TestClient, bridge: dict, raw_id: str) -> None:
    # The ingestion route's own path takes plain ids only; these go to FastAPI's handler.
    response = client.post(
        f"/v1/bridges/{raw_id}/passages",
        content=json.dumps(good_body()),
        headers={"content-type": "application/json"},
    )
    assert_problem(response, 422, f"bridge id {raw_id!r}")
    assert response.json()["errors"][0]["loc"] == ["path", "bridge_id"]


def test_a_bridge_id_with_leading_zeros_is_the_bridge(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    # FastAPI reads "007" as 7; so does the route's own path.
    response = client.post(
        f"/v1/bridges/000{bridge['id']}/passages",
        content=json.dumps(good_body()),
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 202, response.text
    assert response.json()["bridge_id"] == bridge["id"]
    assert count_rows(database_url) == (1, 1)


def test_the_ingestion_routes_own_path_runs_every_dependency_it_declares():
    """`_IngestRoute` calls the route's dependencies itself in the common case: a dependency
    added to the route, its router or the app must be added there too, or it would be skipped."""
    from fastapi.dependencies.models import Dependant

    from app.api import passages
    from app.api.access import authorize
    from app.api.schemas.json_body import read_passage_json_body
    from app.config import Settings
    from app.main import create_app

    def calls(dependant: Dependant) -> set[object]:
        return {d.call for d in dependant.dependencies}.union(*(calls(d) for d in dependant.dependencies))

    app = create_app(Settings(database_url="sqlite:///:memory:"))
    (route,) = [r for r in passages.router.routes if isinstance(r, passages._IngestRoute)]
    declared = calls(route.dependant) | {d.dependency for d in app.router.dependencies}
    declared |= {d.dependency for d in passages.router.dependencies}
    assert declared == {authorize, read_passage_json_body}
