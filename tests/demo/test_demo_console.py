"""``shm demo`` tells its story on the console: phases, a healthy window after the baseline, then
the cracked ones; the JSON logs go to a file, not the terminal."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from app.demo import WindowLine, reset_database

ROOT = Path(__file__).resolve().parents[2]
WINDOW = re.compile(r"window (\S+)–(\S+) UTC\s+passages\s+(\d+)\s+DI\s+(\S+) %.*\[(.+)\]$")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.slow
def test_demo_story_on_the_console(tmp_path: Path) -> None:
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if k != "SHM_LOG_JSON"}
    env["SHM_DATABASE_URL"] = f"sqlite:///{tmp_path / 'demo.sqlite3'}"
    # 6 passages/s, 1.5 times the demo's default: 240 for the baseline in 40 s, 360 in each
    # window. The story's length is set by the clock (60 s windows: a whole healthy one after
    # the baseline, then a cracked one), not by the rate; 40/s was more than the feed's
    # simulation keeps up with, so the feed ran flat out, a core for minutes, beside the suite.
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "demo", "--port", str(port), "--rate", "6", "--max-windows", "1"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    lines = [line for line in out.splitlines() if line.strip()]
    # The dashboard URL comes first; no JSON log line reaches the terminal.
    assert lines[0].strip().startswith(f"Dashboard:  http://127.0.0.1:{port}/")
    assert not [line for line in out.splitlines() + done.stderr.splitlines() if line.startswith("{")]
    assert (tmp_path / "var" / "shm.log").stat().st_size > 0

    def index(pattern: str) -> int:
        return next(i for i, line in enumerate(lines) if re.search(pattern, line))

    phase1, baseline, phase2, phase3 = (
        index("phase 1/3"),
        index("baseline .* activated"),
        index("phase 2/3"),
        index("phase 3/3"),
    )
    assert phase1 < baseline < phase2 < phase3
    windows = [(i, WINDOW.search(line)) for i, line in enumerate(lines) if WINDOW.search(line)]
    healthy = [(i, m) for i, m in windows if m.group(5) == "healthy"]
    cracked = [(i, m) for i, m in windows if m.group(5) == "crack"]
    assert healthy, out
    assert cracked, out
    # A whole healthy window after the baseline is shown before the crack's first window,
    # and the crack raises the DI well above it.
    # (Lines of the alert receiver may come between them: only the order of windows counts.)
    assert healthy[0][0] < cracked[0][0]
    assert healthy[-1][0] < cracked[0][0]
    di_healthy = float(healthy[-1][1].group(4))
    di_cracked = float(cracked[0][1].group(4))
    assert di_cracked > di_healthy + 10, out


def test_window_line_shows_no_invented_numbers() -> None:
    from datetime import UTC, datetime

    line = WindowLine(
        datetime(2026, 1, 1, 0, 0, tzinfo=UTC),
        datetime(2026, 1, 1, 0, 1, tzinfo=UTC),
        240,
        3.25,
        1.0,
        "healthy",
    ).text()
    assert "DI   3.2 %" in line or "DI    3.2 %" in line
    assert "score —" in line and "threshold —" in line and "state —" in line


def test_reset_deletes_only_a_sqlite_file(tmp_path: Path) -> None:
    database = tmp_path / "shm.sqlite3"
    for suffix in ("", "-wal", "-shm"):
        Path(f"{database}{suffix}").write_text("x")
    assert reset_database(f"sqlite:///{database}") == str(database)
    assert not list(tmp_path.iterdir())
    with pytest.raises(SystemExit, match="only deletes a SQLite file"):
        reset_database("postgresql+psycopg://postgres@127.0.0.1:5432/shm")
