"""Passages without a DAF say why: refused when nothing was recorded, a reason otherwise.

Before, an all-zero passage and a compression-only one were both accepted and ended `processed`
with every DAF null and no word on why (issue 7, item 8).
"""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.worker.loop import Worker
from tests.api.helpers import MEASURED_AT, count_rows
from tests.synthetic import passage_body


def _drain(client: TestClient) -> int:
    app = client.app
    return Worker(app.state.session_factory, app.state.settings).drain()  # type: ignore[attr-defined]


def _with_traces(body: dict, edit) -> dict:  # type: ignore[no-untyped-def]
    return body | {
        "strain_microstrain": {code: edit(code, s) for code, s in body["strain_microstrain"].items()}
    }


def test_an_all_zero_or_constant_passage_is_refused_naming_the_problem(
    client: TestClient, bridge: dict, database_url: str
) -> None:
    before = count_rows(database_url)
    base = passage_body("flat", MEASURED_AT, 20.0, n_samples=400)
    for edit, what in (
        (lambda _c, s: [0.0] * len(s), "all zero"),
        (lambda c, s: [float(len(c))] * len(s), "each constant"),
    ):
        response = client.post(f"/v1/bridges/{bridge['id']}/passages", json=_with_traces(base, edit))
        assert response.status_code == 422, response.text
        errors = response.json()["errors"]
        assert [e["type"] for e in errors] == ["no_dynamic_response"]
        assert errors[0]["loc"] == ["body", "strain_microstrain"] and what in errors[0]["msg"]
    batch = {
        "passages": [
            _with_traces(base, lambda _c, s: [0.0] * len(s)),
            passage_body("live", MEASURED_AT, 20.0),
        ]
    }
    results = client.post(f"/v1/bridges/{bridge['id']}/passages/batch", json=batch).json()["results"]
    assert [r["status_code"] for r in results] == [422, 202]
    assert count_rows(database_url)[0] == before[0] + 1  # only the live one was stored


def test_a_compression_only_passage_is_processed_with_the_reason(client: TestClient, bridge: dict) -> None:
    # The vendor's sign reversed: every gauge reads compression.
    body = _with_traces(passage_body("reversed", MEASURED_AT, 20.0), lambda _c, s: [-v for v in s])
    posted = client.post(f"/v1/bridges/{bridge['id']}/passages", json=body)
    assert posted.status_code == 202, posted.text
    assert _drain(client) == 1
    passage = client.get(f"/v1/passages/{posted.json()['id']}").json()
    assert passage["status"] == "processed"
    assert set(passage["daf"].values()) == {None}
    reason = passage["daf_reason"]
    assert reason.startswith(f"no DAF at {len(passage['daf'])} of {len(passage['daf'])} sensors")
    assert "no tension peak" in reason and "tension positive" in reason


def test_a_dead_gauge_is_named_and_the_others_keep_their_dafs(client: TestClient, bridge: dict) -> None:
    from app.analysis.daf import REASON_CONSTANT

    body = _with_traces(
        passage_body("dead-a3", MEASURED_AT, 20.0), lambda c, s: [0.0] * len(s) if c == "A3" else s
    )
    healthy = passage_body("healthy", MEASURED_AT, 21.0)
    ids = [client.post(f"/v1/bridges/{bridge['id']}/passages", json=b).json()["id"] for b in (body, healthy)]
    assert _drain(client) == 2
    dead, live = (client.get(f"/v1/passages/{i}").json() for i in ids)
    assert dead["daf"]["A3"] is None
    assert all(v is not None for code, v in dead["daf"].items() if code != "A3")
    assert dead["daf_reason"] == f"no DAF at 1 of {len(dead['daf'])} sensors: A3 ({REASON_CONSTANT})"
    assert live["daf_reason"] is None
