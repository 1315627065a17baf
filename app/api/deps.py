"""Typed dependencies: a route's signature reads like a sentence."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.engine import unit_of_work


def get_session(request: Request) -> Iterator[Session]:
    """The request's unit of work: commits when the route returns, rolls back on error."""
    with unit_of_work(request.app.state.session_factory) as session:
        yield session


def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
