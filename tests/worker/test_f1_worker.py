"""f1 per passage and per window through the worker (SQLite and PostgreSQL).

Checked against things independent of the storage code: the simulator's modal analysis (the
f1 the tail of a simulated crossing must show), and `app.analysis.f1.aggregate_f1` run from
scratch on the passages each window holds.
"""

from __future__ import annotations

import math
from datetime import datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis.f1 import REASON_TAIL_TOO_SHORT, aggregate_f1
from app.config import Settings
from app.db.engine import unit_of_work
from app.db.models import Bridge, DamageWindow, Passage
from app.db.repositories.windows import WindowRange, windows_between
from app.services.views import WindowView, window_views
from app.worker.loop import Worker
from app.worker.reprocess import reprocess_bridge
from simulator import scenario as scen
from simulator.output import MeasurementNoise, passage_document
from tests.factories import T0, add_queued_passage, make_bridge, make_passage, speeds_m_s
from tests.synthetic import PAPER_TRUCK_AXLE_SPACINGS_M, crossing_duration_s

TAIL_S = 2.0
RATE_HZ = 1000.0


def settings_for(database_url: str) -> Settings:
    return Settings(database_url=database_url, worker_batch_size=20)


def store_document(session: Session, bridge: Bridge, document: dict, measured_at: datetime) -> Passage:
    """A queued passage from an ingestion document (the simulator's), as ingestion stores it."""
    codes = list(document["strain_microstrain"])
    return add_queued_passage(
        session,
        bridge.id,
        document["passage_id"],
        np.array([document["strain_microstrain"][c] for c in codes]),
        codes,
        measured_at=measured_at,
        speed_m_s=document["speed_m_s"],
        axle_weights_kn=document["axle_weights_kn"],
        axle_spacings_m=document["axle_spacings_m"],
        sampling_rate_hz=document["sampling_rate_hz"],
        temperature_c=document.get("temperature_c"),
    )


@pytest.fixture(scope="module")
def simulated_crossing():
    """The paper's truck at 20 m/s over the paper's plate, with a 2 s free-vibration tail."""
    built = scen.build(scen.load_scenario("paper_healthy_20ms").with_overrides(tail_s=TAIL_S))
    return built, built.run()


def test_worker_stores_the_modal_f1_of_a_simulated_crossing_with_a_tail(
    factory, database_url: str, simulated_crossing
) -> None:
    # The same crossing under three noise draws: 0.1 % of each gauge's peak, then 2 % twice.
    # This crossing's tail starts at 2 % of the peak strain, so at 2 % noise one passage's
    # standard error is about 0.23 % (0.09 % at 0.1 % noise, where the plate's other modes in
    # the tail, not the noise, set the residual): a single noisy passage is checked against its
    # stated standard error, the quiet one against 0.2 %; the 0.1 % target is the daily
    # aggregate's (the window test below).
    built, result = simulated_crossing
    modal_f1_hz = built.f1_hz()
    noise_fractions = (0.001, 0.02, 0.02)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        for seed, fraction in enumerate(noise_fractions):
            document = passage_document(
                result,
                built.vehicle,
                passage_id=f"sim-{seed}",
                measured_at=T0,
                noise=MeasurementNoise(relative_to_peak=fraction, seed=seed),
                temperature_c=8.0 + seed,
            )
            store_document(session, bridge, document, T0 + timedelta(minutes=seed))
        bridge_id = bridge.id
    assert Worker(factory, settings_for(database_url)).drain() == 3
    with unit_of_work(factory) as session:
        passages = session.scalars(select(Passage).order_by(Passage.id)).all()
        for passage, fraction in zip(passages, noise_fractions, strict=True):
            assert passage.f1_reason is None, passage.f1_reason
            assert passage.f1_hz is not None and passage.f1_standard_error_hz is not None
            assert passage.f1_quality_db is not None and passage.f1_quality_db > 25.0
            error_hz = abs(passage.f1_hz - modal_f1_hz)
            assert error_hz < 4.0 * passage.f1_standard_error_hz
            if fraction < 0.01:
                assert error_hz < 0.002 * modal_f1_hz
                assert passage.f1_standard_error_hz < 0.0015 * modal_f1_hz
            else:
                assert passage.f1_standard_error_hz < 0.003 * modal_f1_hz
        (window,) = _windows(session, bridge_id).values()
    assert window["f1_count"] == 3
    assert window["f1_hz"] == pytest.approx(modal_f1_hz, rel=0.002)  # dominated by the quiet passage
    assert window["mean_temperature_c"] == pytest.approx(9.0)


def test_a_passage_without_a_tail_stores_no_f1_and_its_reason(factory, database_url: str) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        make_passage(session, bridge, "no-tail", T0, 16.0)  # the record ends at the exit
        bridge_id = bridge.id
    Worker(factory, settings_for(database_url)).drain()
    with unit_of_work(factory) as session:
        passage = session.scalars(select(Passage)).one()
        assert passage.status == "processed"
        assert passage.f1_hz is None and passage.f1_standard_error_hz is None
        assert passage.f1_reason is not None and passage.f1_reason.startswith(REASON_TAIL_TOO_SHORT)
        window = session.scalars(select(DamageWindow).where(DamageWindow.bridge_id == bridge_id)).one()
        assert window.f1_count == 0 and window.f1_sum_weight_per_hz2 == 0.0
        (read,) = _windows(session, bridge_id).values()
    assert read["f1_hz"] is None and read["f1_standard_error_hz"] is None and read["f1_count"] == 0
    assert read["mean_temperature_c"] is None  # the factory's passages state no temperature


def _windows(session: Session, bridge_id: int) -> dict[datetime, WindowView]:
    """The windows as the API shows them (f1 derived from the stored sums)."""
    rows = windows_between(session, WindowRange(bridge_id, None, None, 10_000))
    return {view["window_start"]: view for view in window_views(rows, damage_score_threshold=None)}


def test_window_f1_equals_the_aggregate_from_scratch_and_survives_reprocessing(
    factory, database_url: str
) -> None:
    # 36 passages with a 2 s tail over two days (batches of 20 add to the same window twice),
    # three without a tail (no f1), one multiple-presence passage (not counted in windows).
    n_samples = {}
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        for i, speed in enumerate(speeds_m_s(40, seed=11)):
            duration_s = crossing_duration_s(float(speed), PAPER_TRUCK_AXLE_SPACINGS_M)
            with_tail = i % 13 != 5
            n = math.ceil(duration_s * RATE_HZ) + 1 + (round(TAIL_S * RATE_HZ) if with_tail else 0)
            passage = make_passage(
                session,
                bridge,
                f"p-{i}",
                T0 + i * timedelta(hours=1.2),
                float(speed),
                multiple_presence=i == 7,
                n_samples=n,
                noise_microstrain=0.5,
                seed=i,
                dynamic_phase_rad=0.3 * (i % 7),
            )
            passage.temperature_c = None if i % 10 == 3 else 5.0 + 0.25 * i
            n_samples[passage.id] = n
        bridge_id = bridge.id
    settings = settings_for(database_url)
    assert Worker(factory, settings).drain() == 40

    with unit_of_work(factory) as session:
        windows = _windows(session, bridge_id)
        passages = session.scalars(select(Passage).where(Passage.bridge_id == bridge_id)).all()
        assert sum(p.f1_hz is not None for p in passages) == 37  # the 3 without a tail have none
        assert len(windows) == 2
        for start, window in windows.items():
            counted = [p for p in passages if p.window_start == start and not p.multiple_presence]
            with_f1 = [p for p in counted if p.f1_hz is not None]
            scratch = aggregate_f1(
                np.array([p.f1_hz for p in with_f1], dtype=float),
                np.array([p.f1_standard_error_hz for p in with_f1], dtype=float),
                rejection_sigmas=1e9,
            )
            assert window["f1_count"] == scratch.count == len(with_f1)
            assert window["f1_hz"] == pytest.approx(scratch.f1_hz, rel=1e-12)
            assert window["f1_standard_error_hz"] == pytest.approx(scratch.standard_error_hz, rel=1e-9)
            temperatures = [p.temperature_c for p in counted if p.temperature_c is not None]
            assert window["mean_temperature_c"] == pytest.approx(float(np.mean(temperatures)), rel=1e-12)
            # The synthetic bridge's f1 (4.24 Hz), with a daily standard error well under 0.1 %.
            assert window["f1_hz"] is not None and window["f1_standard_error_hz"] is not None
            assert window["f1_hz"] == pytest.approx(4.24, rel=0.002)
            assert window["f1_standard_error_hz"] < 0.001 * window["f1_hz"]
        before = {start: dict(w) for start, w in windows.items()}

    report = reprocess_bridge(factory, settings, bridge_id, progress=False)
    assert report.ok and report.processed == 40
    with unit_of_work(factory) as session:
        after = {start: dict(w) for start, w in _windows(session, bridge_id).items()}
    assert after.keys() == before.keys()
    for start in before:
        for key in ("f1_hz", "f1_standard_error_hz", "mean_temperature_c"):
            assert after[start][key] == pytest.approx(before[start][key], rel=1e-12)
        assert after[start]["f1_count"] == before[start]["f1_count"]
