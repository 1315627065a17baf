"""Read-only SQL for the dashboard: per-bridge overview figures, trend series, recent passages.

Every statement here is one indexed query per page section (no per-row queries), so that a
page over a bridge with a year of windows and 10^5 passages renders in a few tens of ms.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import Bridge, DamageWindow, Passage, PassageTrace


@dataclass(frozen=True)
class WindowPoint:
    """One stored window, as the trend plot needs it."""

    window_start: datetime
    window_end: datetime
    n_passages: int
    di_percent: float | None
    di_by_group_percent: dict[str, float | None]
    coverage: float | None
    n_cells: int
    baseline_id: int | None
    damage_score: float | None = None


def latest_windows(session: Session, bridge_ids: list[int]) -> dict[int, DamageWindow]:
    """The newest stored window of each bridge (by start)."""
    if not bridge_ids:
        return {}
    newest = (
        select(DamageWindow.bridge_id, func.max(DamageWindow.window_start).label("start"))
        .where(DamageWindow.bridge_id.in_(bridge_ids))
        .group_by(DamageWindow.bridge_id)
        .subquery()
    )
    rows = session.scalars(
        select(DamageWindow).join(
            newest,
            (DamageWindow.bridge_id == newest.c.bridge_id) & (DamageWindow.window_start == newest.c.start),
        )
    )
    return {w.bridge_id: w for w in rows}


def last_measured_at(session: Session, bridge_ids: list[int]) -> dict[int, datetime]:
    """The newest passage time of each bridge.

    One ``max`` per bridge (a correlated subquery): each is a single probe of
    ix_passages_bridge_measured, where a GROUP BY over the bridges scans their passages.
    """
    if not bridge_ids:
        return {}
    newest = (
        select(func.max(Passage.measured_at))
        .where(Passage.bridge_id == Bridge.id)
        .correlate(Bridge)
        .scalar_subquery()
    )
    rows = session.execute(select(Bridge.id, newest).where(Bridge.id.in_(bridge_ids)))
    return {int(b): t for b, t in rows if t is not None}


def passages_since(session: Session, bridge_ids: list[int], since: datetime) -> dict[int, int]:
    """Passages measured at or after ``since``, per bridge."""
    if not bridge_ids:
        return {}
    rows = session.execute(
        select(Passage.bridge_id, func.count())
        .where(Passage.bridge_id.in_(bridge_ids), Passage.measured_at >= since)
        .group_by(Passage.bridge_id)
    )
    return {int(b): int(n) for b, n in rows}


def status_counts(session: Session, statuses: tuple[str, ...]) -> dict[tuple[int, str], int]:
    """``{(bridge id, status): count}`` for the given statuses (ix_passages_status_id narrows them)."""
    rows = session.execute(
        select(Passage.bridge_id, Passage.status, func.count())
        .where(Passage.status.in_(statuses))
        .group_by(Passage.bridge_id, Passage.status)
    )
    return {(int(b), str(s)): int(n) for b, s, n in rows}


def window_points(
    session: Session, bridge_id: int, start: datetime | None, end: datetime | None, limit: int
) -> list[WindowPoint]:
    """The newest ``limit`` windows overlapping [start, end), returned oldest first."""
    w = DamageWindow
    stmt = select(
        w.window_start,
        w.window_end,
        w.n_passages,
        w.di_percent,
        w.di_by_group_percent,
        w.coverage,
        w.n_cells,
        w.baseline_id,
        w.damage_score,
    ).where(w.bridge_id == bridge_id)
    if start is not None:
        stmt = stmt.where(w.window_end > start)
    if end is not None:
        stmt = stmt.where(w.window_start < end)
    rows = session.execute(stmt.order_by(w.window_start.desc()).limit(limit)).all()
    return [
        WindowPoint(
            window_start=r[0],
            window_end=r[1],
            n_passages=int(r[2]),
            di_percent=r[3],
            di_by_group_percent=dict(r[4] or {}),
            coverage=r[5],
            n_cells=int(r[6]),
            baseline_id=r[7],
            damage_score=r[8],
        )
        for r in reversed(rows)
    ]


def window_extent(session: Session, bridge_id: int) -> tuple[datetime | None, datetime | None]:
    """Start of the first and end of the last stored window of a bridge."""
    first, last = session.execute(
        select(func.min(DamageWindow.window_start), func.max(DamageWindow.window_end)).where(
            DamageWindow.bridge_id == bridge_id
        )
    ).one()
    return first, last


def recent_passages(session: Session, bridge_id: int, limit: int) -> list[Passage]:
    """The newest passages of a bridge by measurement time."""
    return list(
        session.scalars(
            select(Passage)
            .where(Passage.bridge_id == bridge_id)
            .order_by(Passage.measured_at.desc(), Passage.id.desc())
            .limit(limit)
        )
    )


def get_trace(session: Session, passage_id: int) -> PassageTrace | None:
    return session.get(PassageTrace, passage_id)
