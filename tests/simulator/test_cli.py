"""shm-sim smoke tests: every command with --json, help everywhere, the feed's retries."""

import json
import subprocess
import sys

import httpx
import numpy as np
import pytest

from simulator import cli, feed

BEAM = "beam_moving_force"


def run(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_help_as_a_process():
    done = subprocess.run(
        [sys.executable, "-m", "simulator.cli", "--help"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and "usage: shm-sim" in done.stdout
    for command in ("modes", "crossing", "sweep", "feed"):
        assert command in done.stdout


@pytest.mark.parametrize("command", ["modes", "crossing", "sweep", "feed"])
def test_help_for_every_command(capsys, command):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([command, "--help"])
    assert exit_info.value.code == 0 and f"usage: shm-sim {command}" in capsys.readouterr().out


def test_modes_json_beam_matches_closed_form(capsys):
    code, out, _ = run(capsys, "modes", "--scenario", BEAM, "--n-modes", "3", "--json")
    assert code == 0
    f = json.loads(out)["frequencies_hz"]
    exact = np.pi / (2 * 25.0**2) * np.sqrt(3.5e10 * 1.3901 / 18358) * np.array([1, 4, 9])
    np.testing.assert_allclose(f, exact, rtol=1e-4)


def test_modes_with_damage_reports_the_change(capsys):
    code, out, _ = run(
        capsys, "modes", "--n-modes", "1", "--damage-extent", "full_through", "--damage-loss", "0.1", "--json"
    )
    doc = json.loads(out)
    assert code == 0 and doc["relative_change_percent"][0] == pytest.approx(-1.44, abs=0.15)


def test_crossing_writes_passage_and_truth(capsys, tmp_path):
    passage, truth = tmp_path / "p.json", tmp_path / "t.json"
    code, out, _ = run(
        capsys,
        "crossing",
        "--scenario",
        BEAM,
        "--speed-m-s",
        "22.5",
        "--output",
        str(passage),
        "--truth",
        str(truth),
        "--passage-id",
        "p-1",
        "--measured-at",
        "2026-12-13T10:00:00Z",
        "--json",
    )
    assert code == 0
    summary = json.loads(out)
    doc = json.loads(passage.read_text())
    assert doc["passage_id"] == "p-1" and doc["speed_m_s"] == 22.5
    assert doc["measured_at"] == "2026-12-13T10:00:00.000Z"
    assert set(doc["strain_microstrain"]) == {"Q1", "M1"}
    t = json.loads(truth.read_text())
    assert t["daf_exact"] == summary["daf_exact"]
    assert len(t["static_strain_microstrain"]["M1"]) == len(doc["strain_microstrain"]["M1"])


def test_crossing_without_output_prints_the_passage(capsys):
    code, out, _ = run(capsys, "crossing", "--scenario", BEAM)
    assert code == 0 and "strain_microstrain" in json.loads(out)


def test_sweep_csv_and_json(capsys, tmp_path):
    code, out, err = run(capsys, "sweep", "--scenario", BEAM, "--speeds", "15,25", "--json")
    assert code == 0 and "done: 2" in err  # the progress bar ends on stderr
    rows = json.loads(out)["rows"]
    assert [(r["speed_m_s"], r["sensor"]) for r in rows] == [(15, "Q1"), (15, "M1"), (25, "Q1"), (25, "M1")]
    for r in rows:
        # The MAF underestimates the static peak, so it overestimates the DAF (paper section 3).
        assert r["peak_static_maf_microstrain"] < r["peak_static_exact_microstrain"]
        assert r["daf_maf"] > r["daf_exact"]
    target = tmp_path / "s.csv"
    code, _, _ = run(
        capsys,
        "sweep",
        "--scenario",
        BEAM,
        "--speed-min",
        "20",
        "--speed-max",
        "21",
        "--speed-step",
        "0.5",
        "--quiet",
        "--output",
        str(target),
    )
    lines = target.read_text().splitlines()
    assert (
        code == 0
        and lines[0].startswith("speed_m_s,sensor,group,daf_exact,daf_maf")
        and len(lines) == 1 + 3 * 2
    )


def test_invalid_scenario_exits_2_with_the_field(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"speed_m_s": -3}))
    code, _, err = run(capsys, "crossing", "--scenario", str(bad))
    assert code == 2 and "speed_m_s" in err


def test_feed_registers_and_retries_with_the_same_passage_id(capsys, monkeypatch):
    seen: list[tuple[str, dict]] = []
    failures = {"left": 1}

    def handler(request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        seen.append((request.url.path, body))
        if request.url.path == "/v1/bridges":
            return httpx.Response(201, json={"id": 7})
        if failures["left"]:
            failures["left"] -= 1
            raise httpx.ConnectError("connection refused", request=request)
        return httpx.Response(202, json={"status": "queued"})

    monkeypatch.setattr(
        feed, "_http_client", lambda timeout: httpx.Client(transport=httpx.MockTransport(handler))
    )
    code, out, _ = run(
        capsys,
        "feed",
        "--register",
        "--count",
        "2",
        "--rate",
        "0",
        "--seed",
        "3",
        "--backoff-s",
        "0",
        "--id-prefix",
        "t",
        "--json",
        "--quiet",
    )
    assert code == 0
    lines = [json.loads(line) for line in out.splitlines()]
    assert lines[0] == {"bridge_id": 7} and lines[-1]["accepted"] == 2
    registration = seen[0][1]
    assert set(registration) == {
        "name",
        "span_m",
        "width_m",
        "f1_hz",
        "window_s",
        "velocity_bin_m_s",
        "sensors",
    }
    assert len(registration["sensors"]) == 15 and registration["f1_hz"] == pytest.approx(4.24, abs=0.01)
    posts = [(path, body) for path, body in seen if path == "/v1/bridges/7/passages"]
    assert [b["passage_id"] for _, b in posts] == ["t-000000", "t-000000", "t-000001"]
    assert posts[0][1] == posts[1][1]  # the retry resends the same document
    speeds = [b["speed_m_s"] for _, b in posts[1:]]
    assert all(15 <= v <= 25 for v in speeds) and speeds[0] != speeds[1]


def test_feed_with_start_time_resends_identical_bodies(capsys, monkeypatch):
    bodies: list[dict] = []

    def handler(request: httpx.Request) -> httpx.Response:
        bodies.append(json.loads(request.content))
        return httpx.Response(202 if len(bodies) <= 2 else 200, json={})

    monkeypatch.setattr(
        feed, "_http_client", lambda timeout: httpx.Client(transport=httpx.MockTransport(handler))
    )
    argv = [
        "feed",
        "--bridge-id",
        "1",
        "--count",
        "2",
        "--rate",
        "0",
        "--seed",
        "4",
        "--id-prefix",
        "r",
        "--start-at",
        "2026-12-01T00:00:00Z",
        "--interval-s",
        "30",
        "--json",
        "--quiet",
    ]
    assert run(capsys, *argv)[0] == 0
    code, out, _ = run(capsys, *argv)
    assert code == 0 and json.loads(out)["replayed"] == 2
    assert bodies[:2] == bodies[2:]
    assert [b["measured_at"] for b in bodies[:2]] == ["2026-12-01T00:00:00.000Z", "2026-12-01T00:00:30.000Z"]


def test_reproduce_defaults_are_the_papers_configuration():
    from simulator.reproduce import ReproductionConfig

    args = cli.build_parser().parse_args(["reproduce"])
    parsed = ReproductionConfig(
        tables=args.tables,
        speed_step_m_s=args.speed_step_m_s,
        speed_min_kmh=args.speed_min_kmh,
        speed_max_kmh=args.speed_max_kmh,
        n_modes=args.n_modes,
        road_seed=args.road_seed,
        noise_seed=args.noise_seed,
        noise_draws=args.noise_draws,
        min_dynamic_increment=args.min_dynamic_increment,
    )
    assert parsed == ReproductionConfig()
