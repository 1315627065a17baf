"""``shm demo`` tells its story on the console: phases, a healthy window after the baseline, then
the cracked ones; the JSON logs go to a file, not the terminal."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.demo import WindowLine, reset_database
from tests.demo import early

WINDOW = re.compile(r"window (\S+)–(\S+) UTC\s+passages\s+(\d+)\s+DI\s+(\S+) %.*\[(.+)\]$")


@pytest.mark.slow
def test_demo_story_on_the_console() -> None:
    # Started when collection ended (tests/demo/early.py); this waits for what is left of it.
    directory = early.run_directory()
    early.start(directory)  # nothing if it is already running
    done = early.result(directory)
    port = done.port
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    lines = [line for line in out.splitlines() if line.strip()]
    # The dashboard URL comes first; no JSON log line reaches the terminal.
    assert lines[0].strip().startswith(f"Dashboard:  http://127.0.0.1:{port}/")
    assert not [line for line in out.splitlines() + done.stderr.splitlines() if line.startswith("{")]
    assert (directory / "var" / "shm.log").stat().st_size > 0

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
