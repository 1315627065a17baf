"""Helpers for the API tests: direct database reads (a new engine, not the app's)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from sqlalchemy import create_engine, func, select

from app.db.models import Passage, PassageTrace

MEASURED_AT = datetime(2026, 12, 1, 8, 15, 2, 120000, tzinfo=UTC)


def at(seconds: float) -> datetime:
    """A measurement time `seconds` after 2026-12-01T08:15:02.120Z."""
    return MEASURED_AT + timedelta(seconds=seconds)


def count_rows(database_url: str) -> tuple[int, int]:
    """(passages, passage_traces) as seen by a fresh connection."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as connection:
            n_passages = connection.scalar(select(func.count()).select_from(Passage))
            n_traces = connection.scalar(select(func.count()).select_from(PassageTrace))
        return int(n_passages or 0), int(n_traces or 0)
    finally:
        engine.dispose()


def stored_trace(database_url: str, passage_id: int) -> tuple[list[str], bytes] | None:
    engine = create_engine(database_url)
    try:
        with engine.connect() as connection:
            row = connection.execute(
                select(PassageTrace.sensor_codes, PassageTrace.strain_microstrain_f32).where(
                    PassageTrace.passage_id == passage_id
                )
            ).one_or_none()
        return None if row is None else (list(row[0]), bytes(row[1]))
    finally:
        engine.dispose()
