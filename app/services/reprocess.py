"""Re-processing: rebuild every derived row of a bridge from its raw traces.

Used when the bridge's first frequency changes (the filter span depends on it), or
to check that the stored numbers are what the raw data says. Safe while other
workers run: resetting takes every passage's row lock and clears its claim, so a
worker still holding an old claim finds it gone and drops its results.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import Baseline, Bridge, DamageWindow, Passage, PassageDaf
from app.db.repositories.windows import delete_derived_windows
from app.errors import NotFound
from app.services.baselines import lock_bridge_windows, rebuild_bins
from app.services.damage_index import refresh_windows
from app.worker.loop import Worker, utc_now


@dataclass(frozen=True)
class ReprocessReport:
    bridge_id: int
    passages: int
    processed: int
    rejected: int
    windows: int
    max_di_change_percent: float | None  # vs the DI stored before, same windows

    @property
    def ok(self) -> bool:
        return self.processed + self.rejected == self.passages

    def summary(self) -> str:
        change = (
            "n/a" if self.max_di_change_percent is None else f"{self.max_di_change_percent:.3g}"
        )
        return (
            f"bridge {self.bridge_id}: {self.processed}/{self.passages} passages processed, "
            f"{self.rejected} rejected, {self.windows} windows; "
            f"largest DI change against the stored values: {change} percentage points"
        )


def stored_di(session: Session, bridge_id: int) -> dict[datetime, float | None]:
    return dict(
        session.execute(
            select(DamageWindow.window_start, DamageWindow.di_percent).where(
                DamageWindow.bridge_id == bridge_id
            )
        ).all()
    )


def reset_derived(session: Session, bridge_id: int) -> int:
    """Queue every passage of the bridge again and delete what was derived from them."""
    passage_ids = select(Passage.id).where(Passage.bridge_id == bridge_id)
    session.execute(select(Passage.id).where(Passage.bridge_id == bridge_id).with_for_update()).all()
    session.execute(delete(PassageDaf).where(PassageDaf.passage_id.in_(passage_ids)))
    delete_derived_windows(session, bridge_id)
    result = session.execute(
        update(Passage)
        .where(Passage.bridge_id == bridge_id)
        .values(
            status="queued", attempts=0, claim_token=None, lease_expires_at=None, last_error=None,
            processed_at=None, velocity_bin=None, vehicle_class=None, window_start=None,
            filter_span_samples=None,
        )
    )
    return int(result.rowcount or 0)


def _progress(done: int, total: int) -> None:
    width = 30
    filled = width if total == 0 else int(width * done / total)
    sys.stderr.write(f"\rreprocessing [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
    sys.stderr.flush()


def _largest_change(before: dict, after: dict) -> float | None:
    changes = [
        abs(after[k] - before[k])
        for k in before.keys() & after.keys()
        if before[k] is not None and after[k] is not None
    ]
    return max(changes) if changes else None


def reprocess_bridge(
    settings: Settings, bridge_id: int, *, f1_hz: float | None = None, progress: bool = True
) -> ReprocessReport:
    engine = build_engine(settings.database_url)
    factory = session_factory(engine)
    try:
        with unit_of_work(factory) as session:
            bridge = session.get(Bridge, bridge_id)
            if bridge is None:
                raise NotFound(f"No bridge with id {bridge_id}.")
            if f1_hz is not None:
                if not (math.isfinite(f1_hz) and f1_hz > 0):
                    raise ValueError("f1_hz must be positive")
                bridge.f1_hz = f1_hz
            before = stored_di(session, bridge_id)
            total = reset_derived(session, bridge_id)

        worker = Worker(factory, settings, bridge_id=bridge_id)
        done = 0
        while True:
            outcome = worker.run_once()
            if outcome.claimed == 0:
                break
            done += outcome.processed + outcome.failed
            if progress:
                _progress(min(done, total), total)
        if progress:
            sys.stderr.write("\n")

        with unit_of_work(factory) as session:
            bridge = session.get(Bridge, bridge_id)
            lock_bridge_windows(session, bridge)
            for baseline in session.scalars(select(Baseline).where(Baseline.bridge_id == bridge_id)):
                rebuild_bins(session, bridge, baseline, settings.include_multiple_presence)
            windows = refresh_windows(session, bridge, None, utc_now())
            after = {w.window_start: w.di_percent for w in windows}
            counts = dict(
                session.execute(
                    select(Passage.status, func.count())
                    .where(Passage.bridge_id == bridge_id)
                    .group_by(Passage.status)
                ).all()
            )
        return ReprocessReport(
            bridge_id=bridge_id,
            passages=total,
            processed=int(counts.get("processed", 0)),
            rejected=int(counts.get("rejected", 0)),
            windows=len(after),
            max_di_change_percent=_largest_change(before, after),
        )
    finally:
        engine.dispose()
