"""The one boundary between traffic and strain: :func:`simulate_passages`, and the DAF of records.

``simulate_passages(state, draws)`` turns traffic rows (``simulator.traffic.TrafficDraws``) into
noise-free strain records, one per passage, with the batched modal engine ``simulator.batch``
(modes computed once per bridge state and cached by ``simulator.scenario``; the bridge's one road
profile reused). The batched engine gives the single-crossing solver's strain within 1e-9 of the
peak with the same iteration counts, lead and tail included (``tests/simulator/test_batch.py``),
and computes the free-vibration tail in closed form. Every study passage is its own vehicle
(payload) and speed, so the engine shares nothing between crossings: ``bench/bench_study.py``
measured 56 crossings/s with the 2 s tail against 56/s for ``vbi.simulate_crossing`` on the same
(already built) vehicles with the tail and 96/s without it (one core, load 1.1).

Every record starts at the first axle's arrival on the entry support (no lead: the vendor's
layout the service's ``app.analysis.f1.tail_start_index`` assumes) and runs on for
:data:`TAIL_S` = ``simulator.vbi.REALISTIC_TAIL_S`` (2 s) after the last axle leaves: the
bridge's free vibration, computed, from which the service estimates f1.

Temperature is applied per passage by :func:`stiffness_scaled_solver`: a uniform modulus scale
``s = E(T) / E_ref`` multiplies ``K`` by ``s`` and leaves ``M`` alone, so mass-normalised mode
shapes are unchanged, ``omega -> sqrt(s) omega``, and the static correction ``S K^-1 - ...``
scales by ``1 / s``. The modal damping ratios are kept (a Rayleigh ``C`` with fixed ``alpha,
beta`` would move them by well under 0.1 % of critical over the study's temperatures).

:func:`passage_dafs` measures records as the service does: optional zero-phase low-pass
(``app.analysis.prefilter``), the moving-average static estimate over ``p / f1`` samples with the
bridge's registered (healthy, reference-temperature) f1, and ``max total / max static`` per gauge
(``app.analysis.static_estimate``, ``app.analysis.daf``: the functions that
``app.analysis.passage.analyse_passage`` calls), for several noise draws of each record at once.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from app.analysis.daf import dynamic_amplification
from app.analysis.f1 import estimate_f1, tail_start_index
from app.analysis.prefilter import lowpass_zero_phase
from app.analysis.static_estimate import moving_average_static
from simulator import batch, vbi
from simulator import scenario as scen
from simulator.bridge.base import ModalBasis
from simulator.traffic import LANE_CENTRES_M, TrafficDraws, loaded_vehicle, stiffness_scale

__all__ = [
    "BridgeState",
    "PassageRecord",
    "passage_dafs",
    "passage_measurements",
    "simulate_passages",
    "state_scenario",
    "stiffness_scaled_solver",
]

ROAD_CLASS = "A"
ROAD_SEED = 1
TAIL_S = vbi.REALISTIC_TAIL_S
SPAN_M = 20.0


@dataclass(frozen=True)
class BridgeState:
    """Healthy (``extent`` None) or one crack of the paper's Table 2."""

    key: str
    extent: str | None = None
    loss_percent: int = 0


@dataclass(frozen=True)
class PassageRecord:
    """A noise-free passage record and what the vendor would report with it.

    Attributes
    ----------
    strain_microstrain : ndarray, shape (n_sensors, n_samples), float32
    speed_m_s : float
    axle_spacings_m : tuple of float
    temperature_c : float
    second_kind : int
        0 single truck, 1 follower in the lane, 2 truck in the other lane.
    tail_samples : int
        Samples of free vibration after the last vehicle left (the record without them is the
        crossing window the multiple-presence check expects).
    """

    strain_microstrain: NDArray[np.float32]
    speed_m_s: float
    axle_spacings_m: tuple[float, ...]
    temperature_c: float
    second_kind: int
    tail_samples: int = 0


def state_scenario(
    state: BridgeState, road_class: str = ROAD_CLASS, road_seed: int = ROAD_SEED
) -> scen.Scenario:
    """The simulator scenario of a state: paper plate, uniform 3 m crack at 8.0 m, class A road."""
    damage = (
        None
        if state.extent is None
        else scen.DamageSpec(extent=state.extent, loss_fraction=state.loss_percent / 100.0)
    )
    return scen.Scenario(
        description=f"study: {state.key}",
        damage=damage,
        road=scen.RoadSpec(road_class=road_class, seed=road_seed),
    )


def stiffness_scaled_solver(solver: vbi.ModalSolver, scale: float) -> vbi.ModalSolver:
    """A copy of ``solver`` for the bridge with its modulus multiplied by ``scale`` (module docstring)."""
    if scale == 1.0:
        return solver
    new = copy.copy(solver)
    basis = solver.basis
    new.basis = ModalBasis(basis.frequencies_hz * np.sqrt(scale), basis.shapes, basis.damping_ratios)
    m = basis.n_modes
    columns = solver._columns
    if solver.static_correction:
        new._columns = np.hstack([columns[:, :m], columns[:, m:] / scale])
    new._filters = {}
    return new


@lru_cache(maxsize=64)
def _vehicle(name: str, payload_factor_rounded: float) -> object:
    return loaded_vehicle(name, payload_factor_rounded)


_SCALED: dict[tuple[int, float], vbi.ModalSolver] = {}


def _solver_at(built: scen.BuiltScenario, temperature_c: float) -> vbi.ModalSolver:
    scale = round(float(stiffness_scale(temperature_c)), 4)  # 0.03 degC steps
    key = (id(built.solver), scale)
    if key not in _SCALED:
        if len(_SCALED) > 512:
            _SCALED.clear()
        _SCALED[key] = stiffness_scaled_solver(built.solver, scale)
    return _SCALED[key]


def _crossing(
    built: scen.BuiltScenario, solver: vbi.ModalSolver, vehicle: str, payload: float, speed: float, y_m: float
) -> tuple[NDArray[np.float64], int]:
    """Strain of one crossing with its free-vibration tail, and the tail's samples."""
    crossing = batch.Crossing(_vehicle(vehicle, round(payload, 3)), speed, y_m, built.road)
    result = batch.simulate_crossings(solver, [crossing], dt_s=built.scenario.dt_s, tail_s=TAIL_S)[0]
    return result.strain_microstrain, int(result.n_tail)


def simulate_passages(
    state: BridgeState, draws: TrafficDraws, rng: np.random.Generator | None = None
) -> list[PassageRecord]:
    """Noise-free strain records of the passages ``draws`` on the bridge in ``state``.

    Parameters
    ----------
    state : BridgeState
    draws : TrafficDraws
        One row per passage; ``second_*`` used where ``second_kind > 0``.
    rng : numpy.random.Generator, optional
        Unused by the modal engine (every input is in ``draws``); kept for engines that draw.

    Returns
    -------
    list of PassageRecord
        In the order of ``draws``. Payload factors are rounded to 0.001 (vehicles cached).
    """
    built = scen.build(state_scenario(state))
    dt_s = built.scenario.dt_s
    out = []
    for i in range(len(draws)):
        name = str(draws.vehicle[i])
        temp = float(draws.temperature_c[i])
        solver = _solver_at(built, temp)
        strain, n_tail = _crossing(
            built,
            solver,
            name,
            float(draws.payload_factor[i]),
            float(draws.speed_m_s[i]),
            LANE_CENTRES_M[0] + float(draws.lateral_offset_m[i]),
        )
        kind = int(draws.second_kind[i])
        if kind:
            lane = LANE_CENTRES_M[0] if kind == 1 else LANE_CENTRES_M[1]
            other, _ = _crossing(
                built,
                solver,
                name,
                float(draws.second_payload_factor[i]),
                float(draws.second_speed_m_s[i]),
                lane + float(draws.second_lateral_offset_m[i]),
            )
            shift = round(float(draws.second_delay_s[i]) / dt_s)
            n = max(strain.shape[1], shift + other.shape[1])
            total = np.zeros((strain.shape[0], n))
            total[:, : strain.shape[1]] += strain
            total[:, shift : shift + other.shape[1]] += other
            strain = total
        vehicle = _vehicle(name, 1.0)
        out.append(
            PassageRecord(
                strain_microstrain=strain.astype(np.float32),
                speed_m_s=float(draws.speed_m_s[i]),
                axle_spacings_m=tuple(float(s) for s in vehicle.axle_spacings_m),  # type: ignore[attr-defined]
                temperature_c=temp,
                second_kind=kind,
                tail_samples=n_tail,
            )
        )
    return out


def passage_dafs(
    record: PassageRecord,
    *,
    noise_relative_to_peak: float,
    n_noise: int,
    cutoffs_hz: Sequence[float | None],
    span_samples: int,
    sampling_rate_hz: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """DAF per gauge of ``n_noise`` noisy copies of a record, for each pre-filter cut-off.

    Noise: white, standard deviation ``noise_relative_to_peak`` times the record's largest
    ``|strain|`` (``simulator.output.NoiseSpec`` with ``relative_to_peak``), drawn fresh for
    every copy and shared by the cut-offs (so they are compared on the same noise).

    Returns
    -------
    ndarray, shape (n_noise, n_cutoffs, n_sensors)
    """
    clean = record.strain_microstrain.astype(np.float64)
    noisy = _noisy(clean, noise_relative_to_peak, n_noise, rng)
    return _dafs(noisy, cutoffs_hz, span_samples, sampling_rate_hz)


def passage_measurements(
    record: PassageRecord,
    *,
    noise_relative_to_peak: float,
    n_noise: int,
    cutoffs_hz: Sequence[float | None],
    span_samples: int,
    sampling_rate_hz: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`passage_dafs` and the f1 of the same noisy copies, as the service's worker gets it.

    f1 (``app.analysis.f1.estimate_f1``, default band) is taken from the raw noisy record (the
    worker estimates it before any pre-filter), its tail starting at ``tail_start_index`` from
    the first truck's speed and axles (``app.worker.processing.passage_f1``). A copy the
    estimator rejects gets NaN.

    Returns
    -------
    dafs : ndarray, shape (n_noise, n_cutoffs, n_sensors)
    f1_hz, f1_standard_error_hz : ndarray, shape (n_noise,)
    """
    clean = record.strain_microstrain.astype(np.float64)
    noisy = _noisy(clean, noise_relative_to_peak, n_noise, rng)
    dafs = _dafs(noisy, cutoffs_hz, span_samples, sampling_rate_hz)
    start = tail_start_index(sampling_rate_hz, record.speed_m_s, record.axle_spacings_m, SPAN_M)
    f1 = np.full(n_noise, np.nan)
    se = np.full(n_noise, np.nan)
    for r in range(n_noise):
        estimate = estimate_f1(noisy[r], sampling_rate_hz, start)
        if estimate.f1_hz is not None and estimate.standard_error_hz is not None:
            f1[r], se[r] = estimate.f1_hz, estimate.standard_error_hz
    return dafs, f1, se


def _noisy(
    clean: NDArray[np.float64], noise_relative_to_peak: float, n_noise: int, rng: np.random.Generator
) -> NDArray[np.float64]:
    sigma = noise_relative_to_peak * float(np.abs(clean).max())
    return clean[None, :, :] + sigma * rng.standard_normal((n_noise, *clean.shape))


def _dafs(
    noisy: NDArray[np.float64],
    cutoffs_hz: Sequence[float | None],
    span_samples: int,
    sampling_rate_hz: float,
) -> NDArray[np.float64]:
    out = np.empty((noisy.shape[0], len(cutoffs_hz), noisy.shape[1]))
    for c, cutoff in enumerate(cutoffs_hz):
        total = lowpass_zero_phase(noisy, sampling_rate_hz, cutoff) if cutoff is not None else noisy
        static = moving_average_static(total, span_samples)
        for r in range(noisy.shape[0]):
            out[r, c] = dynamic_amplification(total[r], static[r])
    return out
