"""``shm-sim feed`` against a real loopback server: its JSON summary, and that it stops after
repeated identical refusals with one line saying what the server answered.

The refusal case is the one a newcomer meets: the feed's default passages carry the paper's
15 gauges, and a bridge registered with 3 of them (the README's) refuses every one alike.
"""

from __future__ import annotations

import json

import httpx
import pytest

from simulator import feed
from simulator.cli import main as sim_main
from tests.live_server import live_server

THREE_SENSOR_BRIDGE = {
    "name": "Ballyfermot overpass",
    "span_m": 20,
    "width_m": 9,
    "f1_hz": 4.24,
    "sensors": [
        {"code": "A3", "x_m": 5, "y_m": 4.5, "group": "A"},
        {"code": "B3", "x_m": 10, "y_m": 4.5, "group": "B"},
        {"code": "C3", "x_m": 15, "y_m": 4.5, "group": "C"},
    ],
}
FIXED = ["--rate", "0", "--quiet", "--start-at", "2026-11-01T00:00:00Z", "--interval-s", "60"]


def summary_of(out: str) -> dict:
    """The last stdout line is the summary, one JSON object."""
    return json.loads(out.strip().splitlines()[-1])


def shm_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("shm-sim:")]


def test_feed_stops_after_five_identical_refusals_with_one_line(
    sqlite_url: str, capsys: pytest.CaptureFixture
) -> None:
    with live_server(sqlite_url) as base_url:
        bridge = httpx.post(f"{base_url}/v1/bridges", json=THREE_SENSOR_BRIDGE).json()
        code = sim_main(
            ["feed", "--url", base_url, "--bridge-id", str(bridge["id"]), "--count", "20", *FIXED]
        )
        stored = httpx.get(f"{base_url}/v1/bridges/{bridge['id']}/passages").json()["items"]
    out, err = capsys.readouterr()
    assert code == 1
    summary = summary_of(out)
    assert summary == {
        "bridge_id": bridge["id"],
        "sent": feed.DEFAULT_STOP_AFTER_REFUSALS,
        "accepted": 0,
        "replayed": 0,
        "refused": {"422": feed.DEFAULT_STOP_AFTER_REFUSALS},
        "elapsed_s": summary["elapsed_s"],
        "stopped_reason": "repeated_refusals",
    }
    assert summary["elapsed_s"] > 0
    lines = shm_lines(err)
    assert len(lines) == 1, err  # one line for the five, not one per passage
    assert lines[0].startswith("shm-sim: stopping: 5 consecutive passages")
    # What the server answered: status, problem type, title and the field it names.
    assert "HTTP 422 https://shm.example/problems/" in lines[0]
    assert "strain_microstrain.A1" in lines[0] and "unknown sensor code" in lines[0]
    assert stored == []


def test_feed_summary_counts_accepted_then_replayed(sqlite_url: str, capsys: pytest.CaptureFixture) -> None:
    args = ["--count", "3", "--id-prefix", "replay-test", *FIXED]
    with live_server(sqlite_url) as base_url:
        first = sim_main(["feed", "--url", base_url, "--register", *args])
        first_summary = summary_of(capsys.readouterr().out)
        again = sim_main(["feed", "--url", base_url, "--register", *args])
        again_summary = summary_of(capsys.readouterr().out)
    assert (first, again) == (0, 0)
    expected = {"sent": 3, "refused": {}, "stopped_reason": "count_reached"}
    assert {k: first_summary[k] for k in expected} == expected
    assert {k: again_summary[k] for k in expected} == expected
    assert (first_summary["accepted"], first_summary["replayed"]) == (3, 0)
    # The same options send the same bodies: the service recognises each as a repeat (200).
    assert (again_summary["accepted"], again_summary["replayed"]) == (0, 3)
    assert again_summary["bridge_id"] == first_summary["bridge_id"]


def _scripted_feed(monkeypatch: pytest.MonkeyPatch, answers: list[tuple[int, str]]) -> list[str]:
    """Answer the feed's passages in turn with (status, problem slug); 202 for the rest."""
    left = list(answers)
    seen: list[str] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(json.loads(request.content)["passage_id"])
        status, slug = left.pop(0) if left else (202, "")
        if status == 202:
            return httpx.Response(202, json={"id": len(seen), "status": "queued"})
        problem = {"type": f"https://shm.example/problems/{slug}", "title": slug, "status": status}
        return httpx.Response(status, json=problem, headers={"content-type": "application/problem+json"})

    monkeypatch.setattr(
        feed, "_http_client", lambda timeout: httpx.Client(transport=httpx.MockTransport(handler))
    )
    return seen


def test_each_run_of_identical_refusals_is_one_line_and_a_different_answer_restarts_the_count(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    a, b = (422, "invalid"), (409, "conflict")
    seen = _scripted_feed(monkeypatch, [a, a, (202, ""), a, a, b, a, a, a])
    code = sim_main(
        [
            "feed",
            "--url",
            "http://svc",
            "--bridge-id",
            "1",
            "--count",
            "12",
            "--stop-after-refusals",
            "3",
            *FIXED,
        ]
    )
    out, err = capsys.readouterr()
    summary = summary_of(out)
    assert code == 1 and len(seen) == 9  # stopped at the third a in a row, not at the fifth a overall
    assert summary["refused"] == {"409": 1, "422": 7} and summary["accepted"] == 1
    assert summary["stopped_reason"] == "repeated_refusals"
    lines = shm_lines(err)
    assert len(lines) == 4, err  # a a | 202 | a a | b | a a a (stop)
    assert lines[0].startswith("shm-sim: 2 passages from ") and "HTTP 422" in lines[0]
    assert lines[1].startswith("shm-sim: 2 passages from ") and "HTTP 422" in lines[1]
    assert lines[2].startswith("shm-sim: passage ") and "HTTP 409" in lines[2]
    assert lines[3].startswith("shm-sim: stopping: 3 consecutive") and "HTTP 422" in lines[3]


def test_stop_after_refusals_0_sends_them_all(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    seen = _scripted_feed(monkeypatch, [(422, "invalid")] * 7)
    code = sim_main(
        [
            "feed",
            "--url",
            "http://svc",
            "--bridge-id",
            "1",
            "--count",
            "7",
            "--stop-after-refusals",
            "0",
            *FIXED,
        ]
    )
    out, err = capsys.readouterr()
    assert code == 1 and len(seen) == 7
    assert summary_of(out)["stopped_reason"] == "count_reached"
    assert len(shm_lines(err)) == 1 and "7 passages" in shm_lines(err)[0]
