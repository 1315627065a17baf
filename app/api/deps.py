"""Typed dependencies, all in one place: a route's signature reads like a sentence."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from typing import Annotated

import anyio
from fastapi import Depends, Path, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.api.schemas.common import MAX_ID, MAX_ID_32
from app.config import Settings
from app.db.engine import read_only_session, unit_of_work
from app.services.ingestion import SensorCodeCache


def get_write_session(request: Request) -> Iterator[Session]:
    """A writing unit of work: commits when the route returns, rolls back on error."""
    with unit_of_work(request.app.state.session_factory) as session:
        yield session


async def get_read_session(request: Request) -> AsyncIterator[Session]:
    """A reading session: on SQLite it never waits for the worker's write lock.

    Made on the event loop, since making one touches neither the pool nor the database, and
    closed in a worker thread after the response is sent: before its response, a route that
    reads waits for one trip to the thread pool (its own) instead of two (bench_damage_index).
    Closing ends the read transaction (nothing to commit).
    """
    session = read_only_session(request.app.state.session_factory)
    try:
        yield session
    finally:
        # Shielded: a request cancelled here (its client gone) must still hand its connection
        # back to the pool, not leave it checked out until the session is collected.
        with anyio.CancelScope(shield=True):
            await run_in_threadpool(session.close)


def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_sensor_code_cache(request: Request) -> SensorCodeCache:
    """The app's cache of sensor codes per bridge (made on first use)."""
    state = request.app.state
    cache = getattr(state, "sensor_code_cache", None)
    if cache is None:
        cache = state.sensor_code_cache = SensorCodeCache()
    return cache


ReadSessionDep = Annotated[Session, Depends(get_read_session)]
"""A session for routes that only read (on SQLite it takes no write lock)."""

# FastAPI runs the exit code of a default ("request"-scoped) yield dependency only after the
# response has been sent, so a request-scoped session would commit after the client already
# has its 201/202. Writes use the function scope: the unit of work commits when the route
# returns, before the response goes out, and a failed commit becomes an error response
# instead of a lost write.
WriteSessionDep = Annotated[Session, Depends(get_write_session, scope="function")]
"""A session for routes that write; committed before the response is sent."""

SettingsDep = Annotated[Settings, Depends(get_app_settings)]
SensorCodeCacheDep = Annotated[SensorCodeCache, Depends(get_sensor_code_cache)]

#: Ids are 32-bit in the bridges and baselines tables, 64-bit for passages; anything larger
#: cannot exist (and must not reach the driver).
BridgeId = Annotated[int, Path(ge=1, le=MAX_ID_32)]
BaselineId = Annotated[int, Path(ge=1, le=MAX_ID_32)]
PassageId = Annotated[int, Path(ge=1, le=MAX_ID)]
