"""Typed dependencies: a route's signature reads like a sentence."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.engine import unit_of_work


def get_session(request: Request) -> Iterator[Session]:
    """A writing unit of work: commits when the route returns, rolls back on error."""
    with unit_of_work(request.app.state.session_factory) as session:
        yield session


def get_read_session(request: Request) -> Iterator[Session]:
    """A reading unit of work: on SQLite it never waits for the worker's write lock."""
    with unit_of_work(request.app.state.session_factory, read_only=True) as session:
        yield session


def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


SessionDep = Annotated[Session, Depends(get_read_session)]
"""For routes that only read; writes use a function-scoped `get_session` (see app/api/bridges.py)."""
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
