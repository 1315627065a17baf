"""The README's quick sequence, run as written against a real loopback server.

README "Using the API": register the 3-sensor example bridge (the first ``curl``), simulate a
crossing that fits it (``shm-sim crossing --sensors A3,B3,C3 --output passage.json``) and
post the file (``curl ... -d @passage.json``). The commands are read from the README itself,
so an edit that breaks the sequence breaks this test; the curl lines are parsed with shlex
and sent with httpx (only the flags the README uses are understood: an unknown one fails).
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import httpx
import pytest

from simulator.cli import main as sim_main
from tests.live_server import live_server

README = Path(__file__).resolve().parents[1] / "README.md"


def sh_blocks(text: str) -> list[str]:
    return re.findall(r"```sh\n(.*?)```", text, re.S)


def commands(block: str) -> list[list[str]]:
    """The block's commands as argument lists, read as a shell reads them (shlex): a quoted
    string may span lines, ``#`` starts a comment."""
    result: list[list[str]] = []
    pending = ""
    for line in block.splitlines():
        pending += line + "\n"
        try:
            words = shlex.split(pending, comments=True)
        except ValueError:  # an open quote: the command goes on on the next line
            continue
        if words:
            result.append(words)
        pending = ""
    assert not pending.strip(), f"unterminated command in the README: {pending!r}"
    return result


def readme_sequence() -> tuple[list[str], list[str], list[str]]:
    """(register curl, shm-sim crossing, passage curl), as the README writes them."""
    blocks = sh_blocks(README.read_text(encoding="utf-8"))
    register = next(
        c for b in blocks for c in commands(b) if c[0] == "curl" and _path(c) == "/v1/bridges" and "-d" in c
    )
    crossing_block = next(b for b in blocks if "shm-sim crossing --sensors" in b)
    crossing, post = commands(crossing_block)[:2]
    return register, crossing, post


def _path(curl: list[str]) -> str:
    url = next(word for word in curl[1:] if word.startswith("localhost:"))
    return "/" + url.split("/", 1)[1]


def run_curl(curl: list[str], base_url: str, cwd: Path) -> httpx.Response:
    """Send a README curl command: -s, -X METHOD, -H 'k: v', -d BODY or -d @FILE, one URL."""
    assert curl[0] == "curl"
    method, headers, body, url = "GET", {}, None, None
    words = iter(curl[1:])
    for word in words:
        if word == "-s":
            continue
        if word == "-X":
            method = next(words)
        elif word == "-H":
            name, value = next(words).split(":", 1)
            headers[name.strip()] = value.strip()
        elif word == "-d":
            data = next(words)
            body = (cwd / data[1:]).read_bytes() if data.startswith("@") else data.encode()
        elif word.startswith("localhost:"):
            url = base_url + "/" + word.split("/", 1)[1]
        else:
            pytest.fail(f"the README's curl uses {word!r}, which this test does not understand")
    assert url is not None
    return httpx.request(method, url, headers=headers, content=body, timeout=30)


def test_the_readmes_sequence_works_as_written(
    sqlite_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    register, crossing, post = readme_sequence()
    assert crossing[:2] == ["shm-sim", "crossing"] and "--sensors" in crossing
    assert "@passage.json" in post
    monkeypatch.chdir(tmp_path)  # passage.json is written where the commands run
    with live_server(sqlite_url) as base_url:
        response = run_curl(register, base_url, tmp_path)
        assert response.status_code == 201, response.text
        assert response.headers["location"] == "/v1/bridges/1"  # the id the next curl names
        registered = {s["code"] for s in json.loads(register[register.index("-d") + 1])["sensors"]}
        assert sim_main(crossing[1:]) == 0
        body = json.loads((tmp_path / "passage.json").read_text())
        assert set(body["strain_microstrain"]) == registered
        response = run_curl(post, base_url, tmp_path)
        assert response.status_code == 202, response.text
        passage = response.json()
        assert passage["status"] == "queued" and passage["passage_id"] == body["passage_id"]
        # Sent again: a safe retry, the same passage.
        again = run_curl(post, base_url, tmp_path)
        assert again.status_code == 200 and again.json()["id"] == passage["id"]


def test_without_sensors_the_crossing_does_not_fit_that_bridge(tmp_path: Path) -> None:
    """Why the README's crossing names its sensors: the default body has the paper's 15."""
    out = tmp_path / "all.json"
    assert sim_main(["crossing", "--output", str(out)]) == 0
    assert len(json.loads(out.read_text())["strain_microstrain"]) == 15
