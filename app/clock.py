"""Time, in one place: aware UTC datetimes only (the database's clock is in app/db)."""

from __future__ import annotations

from datetime import UTC, datetime


def utc_now() -> datetime:
    return datetime.now(UTC)


def iso_utc(moment: datetime) -> str:
    """ISO 8601 in UTC with a ``Z``, as the API writes times (``2026-12-15T04:37:00Z``)."""
    return moment.astimezone(UTC).isoformat().replace("+00:00", "Z")
