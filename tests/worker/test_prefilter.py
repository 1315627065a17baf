"""The bridge's pre-filter in the worker: a closed form, and change + reprocess = from the start.

Closed form. A record that is a parabola ``P (1 - ((n - c) / h)**2)`` (the static response near
its peak) plus a tone ``A cos(2 pi f (n - c) / fs)`` with a crest at the vertex:

* the moving average over ``m`` samples (odd) of the parabola peaks at the vertex at
  ``P (1 - (m**2 - 1) / (12 h**2))`` (the mean of k**2 over k = -(m-1)/2 .. (m-1)/2), and of the
  tone is ``(A / m) * sin(pi f m / fs) / sin(pi f / fs) * cos(...)`` (the Dirichlet kernel);
* unfiltered, the DAF is ``(P + A) / max_n static(n)``, with ``static(n)`` the sum of both;
* a zero-phase Butterworth low-pass passes a quadratic unchanged (its gain is flat to order 8
  at 0 Hz, so the smoothing kernel's second moment is zero) and takes the tone down by
  ``butterworth_gain(f)`` (5e-7 at 60 Hz with a 10 Hz cut-off), so the filtered DAF is the
  parabola's own, ``1 / (1 - (m**2 - 1) / (12 h**2))``.
Tolerance: 1e-4 on the DAF (stored traces are quantised at 2**-7 microstrain, under 1e-4 of the
50 microstrain peaks; the tone's filtered residue is 3e-6 microstrain).
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.analysis.prefilter import butterworth_gain
from app.analysis.static_estimate import filter_span_samples
from app.config import Settings
from app.db.engine import unit_of_work
from app.db.models import Bridge, DamageWindow, Passage, PassageDaf, Sensor
from app.errors import InvalidInput
from app.services.baselines import create_baseline
from app.services.bridges import update_bridge
from app.worker.loop import Worker
from app.worker.reprocess import reprocess_bridge
from tests.factories import T0, add_queued_passage, make_bridge, make_passage, speeds_m_s
from tests.synthetic import F1_HZ

FS_HZ = 1000.0
CUTOFF_HZ = 10.0
TONE_HZ = 60.0
N_SAMPLES = 2001
CENTRE = 1000
H_SAMPLES = 1200.0
TOLERANCE = 1e-4


class _Cutoff:
    def __init__(self, cutoff_hz: float | None) -> None:
        self.prefilter_cutoff_hz = cutoff_hz


def _insert_record(session: Session, bridge: Bridge, vendor_id: str, strain: np.ndarray) -> None:
    add_queued_passage(
        session,
        bridge.id,
        vendor_id,
        strain,
        [s.code for s in bridge.sensors],
        measured_at=T0,
        speed_m_s=20.0,
        axle_weights_kn=[60.0, 110.0, 80.0, 80.0, 80.0],
        axle_spacings_m=[3.6, 6.1, 1.3, 1.3],
        sampling_rate_hz=FS_HZ,
    )


def _dafs_by_code(session: Session, bridge_id: int) -> dict[tuple[str, str], float | None]:
    rows = session.execute(
        select(Passage.vendor_passage_id, Sensor.code, PassageDaf.daf)
        .join(PassageDaf, PassageDaf.passage_id == Passage.id)
        .join(Sensor, Sensor.id == PassageDaf.sensor_id)
        .where(Passage.bridge_id == bridge_id)
    )
    return {(p, c): d for p, c, d in rows}


def test_the_filter_takes_the_daf_of_a_parabola_plus_a_tone_to_the_parabolas_own(
    factory: sessionmaker[Session], database_url: str
) -> None:
    n = np.arange(N_SAMPLES) - CENTRE
    peaks = np.linspace(40.0, 60.0, 15)[:, None]  # microstrain, one per gauge
    tone = 0.05 * peaks  # 5 % of each peak
    strain = peaks * (1.0 - (n / H_SAMPLES) ** 2) + tone * np.cos(2 * np.pi * TONE_HZ * n / FS_HZ)
    with unit_of_work(factory) as session:
        filtered = make_bridge(session, "filtered", prefilter_cutoff_hz=CUTOFF_HZ)
        plain = make_bridge(session, "plain")
        _insert_record(session, filtered, "p", strain)
        _insert_record(session, plain, "p", strain)
        ids = filtered.id, plain.id
    assert Worker(factory, Settings(database_url=database_url)).drain() == 2

    m = filter_span_samples(FS_HZ, F1_HZ)
    parabola_daf = 1.0 / (1.0 - (m**2 - 1) / (12.0 * H_SAMPLES**2))
    dirichlet = np.sin(np.pi * TONE_HZ * m / FS_HZ) / (m * np.sin(np.pi * TONE_HZ / FS_HZ))
    near = np.arange(-60, 61)  # the static peak lies within a few tone periods of the vertex
    static = peaks * (1.0 - (near**2 + (m**2 - 1) / 12.0) / H_SAMPLES**2) + tone * dirichlet * np.cos(
        2 * np.pi * TONE_HZ * near / FS_HZ
    )
    plain_daf = ((peaks + tone)[:, 0]) / static.max(axis=1)
    assert float(butterworth_gain(TONE_HZ, CUTOFF_HZ, FS_HZ)) < 1e-6  # what the closed form assumes

    with unit_of_work(factory, read_only=True) as session:
        codes = [s.code for s in session.get(Bridge, ids[0]).sensors]  # type: ignore[union-attr]
        got_filtered = _dafs_by_code(session, ids[0])
        got_plain = _dafs_by_code(session, ids[1])
    filtered_dafs = np.array([got_filtered[("p", c)] for c in codes])
    plain_dafs = np.array([got_plain[("p", c)] for c in codes])
    np.testing.assert_allclose(filtered_dafs, parabola_daf, atol=TOLERANCE)
    np.testing.assert_allclose(plain_dafs, plain_daf, atol=TOLERANCE)
    assert (plain_dafs - parabola_daf).min() > 0.04  # the tone's crest, about A / P, unfiltered


def _load_fleet(session: Session, bridge: Bridge, n: int, start: datetime, seed: int) -> None:
    for i, speed in enumerate(speeds_m_s(n, seed)):
        make_passage(
            session,
            bridge,
            f"{seed}-{i}",
            start + i * timedelta(days=1) / n,
            float(speed),
            dynamic_phase_rad=0.3 * (i % 7),
            noise_microstrain=0.5,  # white noise: what the filter is for
            seed=1000 * seed + i,
        )


def _windows(session: Session, bridge_id: int) -> dict[datetime, tuple[float | None, float | None]]:
    rows = session.execute(
        select(DamageWindow.window_start, DamageWindow.di_percent, DamageWindow.damage_score).where(
            DamageWindow.bridge_id == bridge_id
        )
    )
    return {w: (di, score) for w, di, score in rows}


def test_a_cutoff_changed_then_reprocessed_gives_the_dafs_of_a_bridge_registered_with_it(
    factory: sessionmaker[Session], database_url: str
) -> None:
    settings = Settings(database_url=database_url)
    with unit_of_work(factory) as session:
        from_start = make_bridge(session, "from the start", prefilter_cutoff_hz=CUTOFF_HZ)
        changed = make_bridge(session, "changed later")
        for bridge in (from_start, changed):
            for day in range(3):
                _load_fleet(session, bridge, 12, T0 + timedelta(days=day), seed=day)
        ids = from_start.id, changed.id
    Worker(factory, settings).drain()
    with unit_of_work(factory) as session:
        for bridge_id in ids:
            bridge = session.get(Bridge, bridge_id)
            assert bridge is not None
            create_baseline(
                session,
                bridge,
                name="healthy",
                start=T0,
                end=T0 + timedelta(days=1),
                vehicle_class=None,
                activate=True,
                include_multiple_presence=False,
                now=datetime.now(UTC),
            )
    with unit_of_work(factory, read_only=True) as session:
        assert _dafs_by_code(session, ids[0]) != _dafs_by_code(session, ids[1])

    with unit_of_work(factory) as session:
        bridge = update_bridge(
            session, ids[1], _Cutoff(CUTOFF_HZ), {"prefilter_cutoff_hz"}, datetime.now(UTC)
        )
        assert bridge.prefilter_changed_at is not None  # stale until reprocessed
    report = reprocess_bridge(factory, settings, ids[1], progress=False)
    assert report.ok and report.rejected == 0

    with unit_of_work(factory, read_only=True) as session:
        expected, got = _dafs_by_code(session, ids[0]), _dafs_by_code(session, ids[1])
        assert len(got) == 3 * 12 * 15
        assert got == expected  # the same code on the same raw traces: equal, not close
        assert _windows(session, ids[1]) == _windows(session, ids[0])
        assert all(di is not None for di, _ in _windows(session, ids[1]).values())
        bridge = session.get(Bridge, ids[1])
        assert bridge is not None and bridge.prefilter_changed_at is None


def test_a_cutoff_is_refused_at_or_below_f1_or_above_a_stored_passages_nyquist(
    factory: sessionmaker[Session],
) -> None:
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        make_passage(session, bridge, "slow", T0, 16.0, sampling_rate_hz=200.0)
        bridge_id = bridge.id
    now = datetime.now(UTC)
    for cutoff_hz, kind in ((F1_HZ, "prefilter_below_f1"), (100.0, "above_passage_nyquist")):
        with unit_of_work(factory) as session, pytest.raises(InvalidInput) as caught:
            update_bridge(session, bridge_id, _Cutoff(cutoff_hz), {"prefilter_cutoff_hz"}, now)
        assert [e["type"] for e in caught.value.errors] == [kind]
        assert caught.value.errors[0]["loc"] == ["body", "prefilter_cutoff_hz"]
    with unit_of_work(factory) as session:
        bridge = update_bridge(session, bridge_id, _Cutoff(99.0), {"prefilter_cutoff_hz"}, now)
        assert bridge.prefilter_cutoff_hz == 99.0 and bridge.prefilter_changed_at is not None


def test_reprocess_refuses_an_f1_at_or_above_the_cutoff(
    factory: sessionmaker[Session], database_url: str
) -> None:
    with unit_of_work(factory) as session:
        bridge_id = make_bridge(session, prefilter_cutoff_hz=CUTOFF_HZ).id
    with pytest.raises(InvalidInput, match="pre-filter cut-off"):
        reprocess_bridge(
            factory, Settings(database_url=database_url), bridge_id, f1_hz=CUTOFF_HZ, progress=False
        )
    with unit_of_work(factory, read_only=True) as session:
        assert session.get(Bridge, bridge_id).f1_hz == F1_HZ  # type: ignore[union-attr]
