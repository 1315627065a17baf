"""Re-processing: rebuild every derived row of a bridge from its raw traces.

Used when the bridge's first frequency changes (the filter span depends on it), or
to check that the stored numbers are what the raw data says. Safe while other
workers run and vendors push: the reset locks the bridge row exclusively (workers
wait at their share lock), passages are re-queued and processed by whichever
worker gets them, and the baselines and DI are rebuilt only once no passage of
the bridge is queued or in processing any more.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from app.clock import utc_now
from app.config import Settings
from app.db.engine import unit_of_work
from app.db.models import Bridge, F1Source, PassageStatus
from app.db.repositories.derived import baselines_of_bridge, reset_bridge, status_counts, stored_di
from app.db.repositories.queue import count_unfinished
from app.db.repositories.windows import lock_bridge_and_windows
from app.errors import InvalidInput, NotFound
from app.services.baselines import rebuild_bins
from app.services.damage_index import refresh_windows
from app.worker.loop import DatabaseUnavailable, Worker


@dataclass(frozen=True)
class ReprocessReport:
    bridge_id: int
    passages: int
    processed: int
    rejected: int
    windows: int
    max_di_change_percent: float | None  # against the DI stored before, same windows

    @property
    def ok(self) -> bool:
        return self.processed + self.rejected >= self.passages

    def summary(self) -> str:
        change = "n/a" if self.max_di_change_percent is None else f"{self.max_di_change_percent:.3g}"
        return (
            f"bridge {self.bridge_id}: {self.processed} passages processed, {self.rejected} rejected "
            f"(of {self.passages} re-queued), {self.windows} windows; "
            f"largest DI change against the stored values: {change} percentage points"
        )


def _progress(done: int, total: int) -> None:
    width = 30
    filled = width if total == 0 else min(width, int(width * done / total))
    sys.stderr.write(f"\rreprocessing [{'#' * filled}{'.' * (width - filled)}] {min(done, total)}/{total}")
    sys.stderr.flush()


def _largest_change(before: dict, after: dict) -> float | None:
    changes = [
        abs(after[k] - before[k])
        for k in before.keys() & after.keys()
        if before[k] is not None and after[k] is not None
    ]
    return max(changes) if changes else None


def _reset(session: Session, bridge_id: int, f1_hz: float | None) -> tuple[dict, int]:
    bridge = session.get(Bridge, bridge_id)
    if bridge is None:
        raise NotFound(f"No bridge with id {bridge_id}.")
    if f1_hz is not None:
        if not (math.isfinite(f1_hz) and 0.1 <= f1_hz <= 100):
            raise InvalidInput("f1_hz must be between 0.1 and 100 Hz.")
        # Given by the operator: registered from now on, also on a bridge that was estimating
        # its own (its held passages are re-queued below with all the others).
        bridge.f1_hz = f1_hz
        bridge.f1_source = F1Source.REGISTERED
        bridge.f1_since = utc_now()
        bridge.f1_estimate_standard_error_hz = None
        bridge.f1_estimate_count = None
    before = stored_di(session, bridge_id)
    return before, reset_bridge(session, bridge_id)


def _rebuild(session: Session, bridge_id: int) -> dict:
    bridge = session.get(Bridge, bridge_id)
    if bridge is None:
        raise NotFound(f"No bridge with id {bridge_id}.")
    window_starts = lock_bridge_and_windows(session, bridge_id)
    for baseline in baselines_of_bridge(session, bridge_id):
        rebuild_bins(session, baseline)
    return refresh_windows(session, bridge, window_starts, utc_now())


def reprocess_bridge(
    factory: sessionmaker[Session],
    settings: Settings,
    bridge_id: int,
    *,
    f1_hz: float | None = None,
    progress: bool = True,
) -> ReprocessReport:
    with unit_of_work(factory) as session:
        before, total = _reset(session, bridge_id, f1_hz)

    worker = Worker(factory, settings, bridge_id=bridge_id)
    done = 0
    while True:
        try:
            outcome = worker.run_once()
        except DatabaseUnavailable:
            time.sleep(settings.worker_poll_interval_s * 4)  # claims were given back; try again
            continue
        done += outcome.processed + outcome.failed
        if progress:
            _progress(done, total)
        if outcome.claimed:
            continue
        with unit_of_work(factory, read_only=True) as session:
            if count_unfinished(session, bridge_id) == 0:
                break
        # Other workers still hold claims on this bridge: wait for them (or for
        # their leases to run out, after which this worker takes the passages over).
        time.sleep(settings.worker_poll_interval_s)
    if progress:
        sys.stderr.write("\n")

    with unit_of_work(factory) as session:
        after = _rebuild(session, bridge_id)
        counts = status_counts(session, bridge_id)
    return ReprocessReport(
        bridge_id=bridge_id,
        passages=total,
        processed=counts.get(PassageStatus.PROCESSED, 0),
        rejected=counts.get(PassageStatus.REJECTED, 0),
        windows=len(after),
        max_di_change_percent=_largest_change(before, after),
    )
