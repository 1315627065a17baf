"""Start ``shm demo`` as soon as the session's tests are known, and let its test read it at the end.

Why. The demo's story is set by its clock (60 s windows: a baseline, a whole healthy window, a
cracked one), about four minutes in which the demo itself is mostly idle. Run inside its test,
it held one of ``make test``'s two processes for those minutes. Started when collection ends, it
runs beside the other tests, and its test, scheduled last, only waits for what is left and
checks the output.

One process starts it: the first pytest-xdist worker, or pytest itself without xdist. Its
files go to a directory named after the run (``PYTEST_XDIST_TESTRUNUID``, shared by the run's
workers), so the test finds them on whichever worker it runs, and the starting process waits for
the demo before it exits.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

DEMO_TEST = "tests/demo/test_demo_console.py::test_demo_story_on_the_console"
#: The demo's own bound; the test's wait is bounded by it too.
TIMEOUT_S = 600.0
_waiters: list[threading.Thread] = []


@dataclass(frozen=True)
class DemoRun:
    """What the demo printed and how it ended."""

    directory: Path
    port: int
    returncode: int
    stdout: str
    stderr: str


def run_directory() -> Path:
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or os.environ.setdefault(
        "SHM_TEST_DEMO_RUN", uuid.uuid4().hex
    )
    return Path(tempfile.gettempdir()) / f"shm-demo-{run}"


def is_starter() -> bool:
    return os.environ.get("PYTEST_XDIST_WORKER") in (None, "gw0")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start(directory: Path) -> None:
    """Start the demo writing into ``directory`` (nothing if it is already there)."""
    try:
        directory.mkdir(parents=True)
    except FileExistsError:
        return
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if k != "SHM_LOG_JSON"}
    env["SHM_DATABASE_URL"] = f"sqlite:///{directory / 'demo.sqlite3'}"
    # 6 passages/s, 1.5 times the demo's default: 240 for the baseline in 40 s, 360 in each
    # window. The story's length is set by the clock, not by the rate; 40/s was more than the
    # feed's simulation keeps up with, so the feed ran flat out, a core for minutes.
    stdout = open(directory / "stdout", "w")  # noqa: SIM115 - closed by the waiter
    stderr = open(directory / "stderr", "w")  # noqa: SIM115
    try:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "app.cli",
                "demo",
                "--port",
                str(port),
                "--rate",
                "6",
                "--max-windows",
                "1",
            ],
            cwd=directory,
            env=env,
            stdout=stdout,
            stderr=stderr,
            text=True,
        )
    except OSError as exc:  # the test then fails at once with the reason, not after the timeout
        stderr.write(f"could not start the demo: {exc}\n")
        stdout.close()
        stderr.close()
        (directory / "port").write_text(str(port))
        (directory / "returncode").write_text("127")
        return

    def wait() -> None:
        try:
            returncode = process.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            returncode = process.wait()
        finally:
            stdout.close()
            stderr.close()
        (directory / "port").write_text(str(port))
        # Written last, so a reader that sees it sees everything else.
        (directory / "returncode").write_text(str(returncode))

    waiter = threading.Thread(target=wait, name="shm-demo-waiter", daemon=True)
    waiter.start()
    _waiters.append(waiter)


def finish() -> None:
    """Wait for a demo this process started (called as the session ends)."""
    for waiter in _waiters:
        waiter.join(TIMEOUT_S)


def result(directory: Path, timeout_s: float = TIMEOUT_S) -> DemoRun:
    """The demo's outcome, waiting for it to end (at most ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    done = directory / "returncode"
    while not done.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"the demo started in {directory} did not end within {timeout_s:.0f} s")
        time.sleep(0.5)
    return DemoRun(
        directory=directory,
        port=int((directory / "port").read_text()),
        returncode=int(done.read_text()),
        stdout=(directory / "stdout").read_text(),
        stderr=(directory / "stderr").read_text(),
    )


def wait_if_started(timeout_s: float = TIMEOUT_S) -> None:
    """Let a test that must run alone wait for a demo that is running."""
    directory = run_directory()
    if directory.exists():
        result(directory, timeout_s)
