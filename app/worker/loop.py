"""The claim loop: claim a batch, analyse it, write it, repeat.

``shm worker`` runs it in the foreground (first SIGTERM/SIGINT drains the batch in
hand and stops; a second one exits at once); ``shm serve`` runs it in a thread.
"""

from __future__ import annotations

import logging
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from sqlalchemy.orm import Session, sessionmaker

from app.clock import utc_now
from app.config import Settings
from app.db.engine import unit_of_work
from app.db.repositories.queue import ClaimedPassage, claim_and_load, give_back_uncharged
from app.services.damage_index import SensorLayout
from app.services.processing import Failure, Result, WorkerCache, record_batch, sensor_layouts
from app.worker.processing import analyse_claimed

logger = logging.getLogger(__name__)

# Failures of the database, not of the passage: locked past the busy timeout, deadlock
# victim, connection lost, pool exhausted.
TRANSIENT_DATABASE_ERRORS = (OperationalError, PoolTimeout)


class DatabaseUnavailable(Exception):
    """The database failed mid-batch; the batch's claims were given back uncharged."""


@dataclass(frozen=True)
class BatchOutcome:
    claimed: int
    processed: int
    failed: int


class Worker:
    """One worker; several may run against PostgreSQL at once."""

    def __init__(
        self, factory: sessionmaker[Session], settings: Settings, *, bridge_id: int | None = None
    ) -> None:
        self.factory = factory
        self.settings = settings
        self.bridge_id = bridge_id
        self.token = str(uuid.uuid4())
        self.cache = WorkerCache()

    def claim(self) -> tuple[list[ClaimedPassage], dict[int, SensorLayout]]:
        """Claim and load a batch; the claim commits before any processing starts.

        Committing first counts the attempt even when the worker is then killed mid-work,
        so a passage that kills its worker still runs out of attempts.
        """
        with unit_of_work(self.factory) as session:
            claimed = claim_and_load(
                session,
                token=self.token,
                limit=self.settings.worker_batch_size,
                lease_s=self.settings.worker_lease_s,
                max_attempts=self.settings.worker_max_attempts,
                bridge_id=self.bridge_id,
            )
            layouts = sensor_layouts(session, {p.bridge_id for p in claimed}, self.cache)
        return claimed, layouts

    def run_once(self) -> BatchOutcome:
        """Claim, analyse and write one batch.

        Raises `DatabaseUnavailable` when the database failed (locked, connection lost):
        the claims are then given back without counting an attempt, since a passage is
        not at fault for the database's trouble; the caller backs off.
        """
        claimed, layouts = self.claim()
        if not claimed:
            return BatchOutcome(0, 0, 0)
        ids = [p.passage_id for p in claimed]
        analysed, failures = analyse_claimed(claimed, layouts, self.settings.include_multiple_presence)
        try:
            written = self._write(analysed, failures)
        except TRANSIENT_DATABASE_ERRORS as exc:
            self._give_back(ids)
            raise DatabaseUnavailable(f"database unavailable: {type(exc).__name__}") from exc
        logger.info(
            "batch processed",
            extra={"claimed": len(ids), "processed": written, "failed": len(failures)},
        )
        return BatchOutcome(len(ids), written, len(failures))

    def _give_back(self, ids: list[int]) -> None:
        try:
            with unit_of_work(self.factory) as session:
                give_back_uncharged(session, ids, self.token)
        except TRANSIENT_DATABASE_ERRORS:
            # Still unreachable: the claims lapse with their lease, and that attempt counts
            # (from outside, a dead database and a dead worker look the same).
            logger.warning("could not give claims back; they lapse with their lease", extra={"n": len(ids)})

    def _write(self, analysed: list[Result], failures: list[Failure]) -> int:
        try:
            with unit_of_work(self.factory) as session:
                written = self._record(session, analysed, failures)
            return len(written)
        except TRANSIENT_DATABASE_ERRORS:
            raise
        except Exception:
            if len(analysed) + len(failures) <= 1:
                raise
            # One bad row must not sink its batch: write the passages one by one,
            # and give back the one that fails with its error.
            logger.exception("batch write failed; retrying passage by passage")
        return self._write_one_by_one(analysed, failures)

    def _write_one_by_one(self, analysed: list[Result], failures: list[Failure]) -> int:
        written = 0
        for result in analysed:
            try:
                with unit_of_work(self.factory) as session:
                    written += len(self._record(session, [result], []))
            except TRANSIENT_DATABASE_ERRORS:
                raise
            except Exception as exc:
                # The reason reaches the vendor through GET /v1/passages: name the kind of
                # failure, keep the database's own message in the log only.
                logger.exception(
                    "storing one passage's results failed", extra={"passage_id": result.passage_id}
                )
                failures = [
                    *failures,
                    Failure(result.passage_id, f"storing results failed ({type(exc).__name__})"),
                ]
        with unit_of_work(self.factory) as session:
            self._record(session, [], failures)
        return written

    def _record(self, session: Session, analysed: list[Result], failures: list[Failure]) -> list[int]:
        return record_batch(
            session,
            analysed,
            failures,
            token=self.token,
            now=utc_now(),
            max_attempts=self.settings.worker_max_attempts,
            cache=self.cache,
        )

    def drain(self, max_batches: int | None = None, stop: threading.Event | None = None) -> int:
        """Process until the queue is empty, ``max_batches`` or ``stop``; return passages processed."""
        processed = 0
        batches = 0
        while (max_batches is None or batches < max_batches) and not (stop and stop.is_set()):
            outcome = self.run_once()
            batches += 1
            if outcome.claimed == 0:
                break
            processed += outcome.processed
        return processed

    def run_forever(self, stop: threading.Event, heartbeat_file: Path | None = None) -> None:
        """Claim and process until ``stop`` is set; a database hiccup is logged and retried.

        With `heartbeat_file`, the file's modification time is set after every loop iteration
        (a batch, an idle poll or a failed batch): ``shm check-heartbeat`` reads its age, so a
        hung loop turns the container unhealthy while a failing database does not.
        """
        logger.info("worker started", extra={"token": self.token})
        while not stop.is_set():
            try:
                outcome = self.run_once()
            except Exception:
                logger.exception("worker batch failed; retrying after a pause")
                _beat(heartbeat_file)
                stop.wait(self.settings.worker_poll_interval_s * 4)
                continue
            _beat(heartbeat_file)
            if outcome.claimed == 0:
                stop.wait(self.settings.worker_poll_interval_s)
        logger.info("worker stopped", extra={"token": self.token})


def _beat(heartbeat_file: Path | None) -> None:
    if heartbeat_file is None:
        return
    try:
        heartbeat_file.touch()
    except OSError:
        logger.warning("cannot touch the heartbeat file %s", heartbeat_file)
