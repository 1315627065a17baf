"""The app's start-up objects leave the cyclic garbage collector (`freeze_startup_objects`)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# A fresh interpreter: in the test process another app may have frozen its objects already.
PROBE = """
import gc, sys
from fastapi.testclient import TestClient
from app.config import Settings
from app.main import create_app, freeze_startup_objects
app = create_app(Settings(database_url="sqlite:///" + sys.argv[1]))
assert gc.get_freeze_count() == 0
with TestClient(app) as client:
    frozen = gc.get_freeze_count()
    # Frozen objects are outside every generation: a full collection no longer visits the app.
    tracked = len(gc.get_objects())
    client.get("/healthz")
print(frozen, tracked, freeze_startup_objects())
"""


def test_the_lifespan_freezes_the_start_up_objects_once_per_process(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-c", PROBE, str(tmp_path / "gc.sqlite3")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    frozen, tracked, froze_again = result.stdout.split()
    assert int(frozen) > 50_000  # the app, its schema, the imported modules
    assert int(tracked) < int(frozen) // 10
    assert froze_again == "False"  # a second app in the process freezes nothing more
