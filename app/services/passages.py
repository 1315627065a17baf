"""Reading stored passages: one, or a bridge's, each with its DAF per sensor once processed."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy.orm import Session

from app.db.models import Passage
from app.db.repositories import passages as repo
from app.errors import NotFound
from app.services.bridges import require_bridge


@dataclass(frozen=True)
class PassageView:
    """A stored passage and, once processed, its DAF per sensor code (None: no static response)."""

    passage: Passage
    daf_by_code: dict[str, float | None] | None

    @property
    def id(self) -> int:
        return self.passage.id


def new_passage_view(passage: Passage) -> PassageView:
    """The view of a passage just stored: no DAF yet."""
    return PassageView(passage, None)


def _with_dafs(session: Session, passages: Sequence[Passage]) -> list[PassageView]:
    dafs = repo.dafs_by_passage(session, [p.id for p in passages if p.status == "processed"])
    return [PassageView(p, (dafs.get(p.id) or {}) if p.status == "processed" else None) for p in passages]


def get_passage(session: Session, passage_id: int) -> PassageView:
    passage = repo.get_passage(session, passage_id)
    if passage is None:
        raise NotFound(f"No passage with id {passage_id}.")
    return _with_dafs(session, [passage])[0]


def views_of(session: Session, passages: Sequence[Passage], known_new: Sequence[bool]) -> list[PassageView]:
    """Views of just-ingested passages; a new one has no DAF yet, so only replays are read."""
    stored = _with_dafs(session, [p for p, new in zip(passages, known_new, strict=True) if not new])
    by_id = {v.passage.id: v for v in stored}
    return [PassageView(p, None) if new else by_id[p.id] for p, new in zip(passages, known_new, strict=True)]


def list_passages(
    session: Session,
    bridge_id: int,
    *,
    start: datetime | None,
    end: datetime | None,
    status: str | None,
    after_id: int | None,
    limit: int,
) -> list[PassageView]:
    require_bridge(session, bridge_id)
    rows = repo.list_passages(
        session, bridge_id, start=start, end=end, status=status, after_id=after_id, limit=limit
    )
    return _with_dafs(session, rows)
