"""The read routes' session: made without touching the pool, always handed back."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import anyio
from sqlalchemy import text

from app.api.deps import get_read_session
from app.db.engine import build_engine, session_factory
from app.db.migrate import upgrade_to_head


def _request(tmp_path: Path):  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'reads.sqlite3'}"
    upgrade_to_head(url)
    engine = build_engine(url)
    return engine, SimpleNamespace(
        app=SimpleNamespace(state=SimpleNamespace(session_factory=session_factory(engine)))
    )


def test_the_session_checks_out_nothing_until_used_and_returns_it_after(tmp_path: Path) -> None:
    engine, request = _request(tmp_path)

    async def read() -> tuple[int, int, int]:
        dependency = get_read_session(request)  # type: ignore[arg-type]
        session = await dependency.__anext__()
        made = engine.pool.checkedout()  # type: ignore[attr-defined]
        assert session.execute(text("SELECT 1")).scalar_one() == 1
        used = engine.pool.checkedout()  # type: ignore[attr-defined]
        await dependency.aclose()
        return made, used, engine.pool.checkedout()  # type: ignore[attr-defined]

    try:
        assert anyio.run(read) == (0, 1, 0)
    finally:
        engine.dispose()


def test_a_request_cancelled_while_closing_still_returns_its_connection(tmp_path: Path) -> None:
    engine, request = _request(tmp_path)

    async def cancelled_read() -> int:
        dependency = get_read_session(request)  # type: ignore[arg-type]
        session = await dependency.__anext__()
        session.execute(text("SELECT 1"))
        with anyio.CancelScope() as scope:
            scope.cancel()  # the client went away: every unshielded await here is cancelled
            await dependency.aclose()
        return engine.pool.checkedout()  # type: ignore[attr-defined]

    try:
        assert anyio.run(cancelled_read) == 0
    finally:
        engine.dispose()
