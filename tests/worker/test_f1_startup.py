"""The start-up f1 estimate against concurrent workers: no passage held for ever, none counted twice."""

from __future__ import annotations

import math
from datetime import timedelta

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.engine import unit_of_work
from app.db.models import Bridge, F1Source, Passage, PassageDaf, PassageStatus
from app.db.repositories import bridges as bridges_repo
from app.db.repositories.queue import claim_and_load
from app.services.bridges import F1_ESTIMATE_MIN_PASSAGES
from app.services.processing import WorkerCache, record_batch, sensor_layouts
from app.worker.loop import Worker
from app.worker.processing import analyse_claimed
from tests.factories import T0, make_bridge, make_passage
from tests.synthetic import PAPER_TRUCK_AXLE_SPACINGS_M, crossing_duration_s


def _estimating_bridge(factory: sessionmaker[Session], n: int) -> int:
    """A bridge registered without f1 and `n` queued passages ringing at 4.2401 Hz for 2 s."""
    with unit_of_work(factory) as session:
        bridge = make_bridge(session, f1_hz=None)
        for i, speed in enumerate(np.random.default_rng(5).uniform(15.0, 18.0, size=n)):
            samples = math.ceil((crossing_duration_s(speed, PAPER_TRUCK_AXLE_SPACINGS_M) + 2.0) * 1000) + 1
            make_passage(
                session,
                bridge,
                f"p-{i}",
                T0 + timedelta(minutes=i),
                float(speed),
                n_samples=samples,
                f1_hz=4.2401,
                noise_microstrain=0.8,
                seed=i,
            )
        return bridge.id


def _claim_and_analyse(factory: sessionmaker[Session], token: str, limit: int):  # type: ignore[no-untyped-def]
    cache = WorkerCache()
    with unit_of_work(factory) as session:
        claimed = claim_and_load(session, token=token, limit=limit, lease_s=600, max_attempts=3)
        layouts = sensor_layouts(session, {c.bridge_id for c in claimed}, cache)
    analysed, failures = analyse_claimed(claimed, layouts, include_multiple_presence=False)
    assert not failures
    return claimed, analysed, cache


def _write(factory: sessionmaker[Session], token: str, analysed, cache) -> list[int]:  # type: ignore[no-untyped-def]
    from app.clock import utc_now

    with unit_of_work(factory) as session:
        return record_batch(session, analysed, [], token=token, now=utc_now(), max_attempts=3, cache=cache)


def _statuses(factory: sessionmaker[Session]) -> dict[str, int]:
    with unit_of_work(factory, read_only=True) as session:
        return dict(session.execute(select(Passage.status, func.count()).group_by(Passage.status)).all())  # type: ignore[arg-type]


def test_a_fix_drops_the_results_of_a_worker_that_claimed_without_an_f1(
    factory: sessionmaker[Session], database_url: str
) -> None:
    n = F1_ESTIMATE_MIN_PASSAGES + 10
    bridge_id = _estimating_bridge(factory, n)
    slow_claimed, slow, slow_cache = _claim_and_analyse(factory, "slow", 10)
    assert all(c.f1_hz is None for c in slow_claimed)
    _, fast, fast_cache = _claim_and_analyse(factory, "fast", n)
    # The fast worker's 50 held passages make the estimate stable: f1 fixed, all re-queued,
    # the slow worker's claims cleared.
    assert len(_write(factory, "fast", fast, fast_cache)) == n - 10
    with unit_of_work(factory, read_only=True) as session:
        bridge = session.get(Bridge, bridge_id)
        assert bridge is not None and bridge.f1_source == F1Source.ESTIMATED and bridge.f1_hz is not None
    assert _statuses(factory) == {PassageStatus.QUEUED: n}
    # The slow worker's results, analysed without an f1, are dropped, not held for ever.
    assert _write(factory, "slow", slow, slow_cache) == []
    assert _statuses(factory) == {PassageStatus.QUEUED: n}

    Worker(factory, Settings(database_url=database_url)).drain()
    assert _statuses(factory) == {PassageStatus.PROCESSED: n}
    with unit_of_work(factory, read_only=True) as session:
        assert session.scalar(select(func.count()).select_from(PassageDaf)) == 15 * n  # each once
        spans = set(session.scalars(select(Passage.filter_span_samples)))
    assert spans == {235}  # round-to-odd of 1000 / 4.24


def test_a_passage_held_by_a_claim_that_read_the_bridge_before_the_fix_is_queued_again(
    factory: sessionmaker[Session], database_url: str
) -> None:
    bridge_id = _estimating_bridge(factory, 3)
    _, held, cache = _claim_and_analyse(factory, "late", 3)
    # The fix commits after this claim read the bridge, and its re-queue did not see the claim.
    with unit_of_work(factory) as session:
        bridges_repo.fix_estimated_f1(session, bridge_id, 4.2401, 0.001, 50, T0)
    assert len(_write(factory, "late", held, cache)) == 3
    assert _statuses(factory) == {PassageStatus.QUEUED: 3}
    Worker(factory, Settings(database_url=database_url)).drain()
    assert _statuses(factory) == {PassageStatus.PROCESSED: 3}
