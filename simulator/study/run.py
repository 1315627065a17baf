"""``shm-sim study``: pools of crossings, healthy and damaged windows, DI and score, end to end.

Cost and what is reused
-----------------------
2,000 independent healthy one-day windows of 300 trucks are 600,000 passages; simulating each is
out of reach in minutes. The study therefore simulates, per (scenario, bridge state), a **pool**
of ``n_crossings`` noise-free crossings, each a fresh draw of the traffic model (speed, payload,
lateral position, temperature, and a second truck for multiple presence), and measures each with
``n_noise`` fresh noise draws: ``n_crossings * n_noise`` noisy passages with their DAFs. Every
baseline and window then draws its passages **with replacement from the pool**.

Why this does not bias the false-alarm rate: conditional on the pool, the baseline's and every
window's passages are independent draws from one and the same distribution (the pool's), which
is exactly the null hypothesis the score is calibrated for; the windows are independent of one
another given the pool. What the pool changes is the population (a finite mixture instead of the
continuous traffic model); the study measures its effect by repeating the healthy false-alarm
count on half the pool (``pool_check`` in the output). Damaged pools reuse the healthy pool's
traffic rows and noise seeds (common random numbers): a damaged window differs from a healthy
one by the damage, not by a different sample of trucks.

Scenarios
---------
``reference``: the issue's setting, constant temperature, one truck at a time, the states of
:data:`~simulator.study.config.REFERENCE_STATES`, every cut-off of ``cutoffs_hz``.
``confounded``: daily +-10 degC cycle and seasons (baseline from ``baseline_first_day``, windows
from ``window_first_day``, ~15 degC warmer on average), 5 % multiple presence; healthy windows in
the same season as the baseline (``same_season``) and in the other (``across_seasons``). Its pool
is a grid (`TemperatureGrid`): ``confounded_vehicles`` single-truck and
``confounded_two_truck_vehicles`` two-truck vehicles, each simulated at every temperature of a
``temperature_grid_step_c`` grid covering both periods and interpolated in between (`_refined`);
a passage at temperature ``T`` takes a vehicle drawn independently of ``T``. Why a grid: a pool
whose crossings each carry their own temperature has only a handful of trucks near any
temperature, so comparing two temperatures compares two handfuls of trucks, a difference every
window shares. Flagged multiple-presence passages are left out by default; the score is computed
plain, temperature-compensated (:mod:`app.analysis.temperature`) and in temperature bins with
each cell's own sd (``score_Tb``; ``score_Tp`` with the pooled sd, across seasons, to show why).
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
import multiprocessing
import os
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from app.analysis.damage_index import damage_index_windows, mean_and_std_from_sums
from app.analysis.damage_score import (
    ScoreCalibration,
    calibrate_score,
    damage_score,
    damage_scores,
    pooled_residual_sd,
)
from app.analysis.presence import check_multiple_presence
from app.analysis.static_estimate import filter_span_samples
from app.analysis.temperature import detrended_daf, fit_temperature_model, temperature_adjusted
from simulator import scenario as scen
from simulator.progress import ProgressBar
from simulator.study.config import CONFOUNDED_STATES, HEALTHY, REFERENCE_STATES, StudyConfig
from simulator.study.engine import BridgeState, passage_measurements, simulate_passages, state_scenario
from simulator.study.results import FALSE_ALARM_CHECK, DetectionRow, HealthyRow, PresenceRow, StudyResult
from simulator.traffic import REFERENCE_TEMPERATURE_C, Climate, TrafficDraws, draw_traffic

__all__ = ["Pool", "run_study"]

SAMPLING_RATE_HZ = 1000.0
CHUNK = 30
REFINE_STEPS = 10
"""Temperatures per simulated grid step in the confounded pool (`_refined`)."""


@dataclass(frozen=True)
class Pool:
    """Noisy passages of one (scenario, state): ``n_crossings * n_noise`` rows."""

    daf: NDArray[np.float64]  # (n, n_cutoffs, n_sensors)
    speed_m_s: NDArray[np.float64]
    temperature_c: NDArray[np.float64]
    kind: NDArray[np.int64]  # 0 single, 1 follower, 2 other lane
    detected: NDArray[np.bool_]  # the record check's flag
    f1_hz: NDArray[np.float64]  # per noisy passage, NaN when the estimator rejected it
    f1_se_hz: NDArray[np.float64]

    def take(self, rows: NDArray[np.int64]) -> Pool:
        return Pool(*(getattr(self, name)[rows] for name in self.__dataclass_fields__))


def _chunk_job(
    state: BridgeState,
    draws: TrafficDraws,
    seed: tuple[int, ...],
    cfg: StudyConfig,
    cutoffs: tuple[float | None, ...],
    span: int,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    records = simulate_passages(state, draws)
    rng = np.random.default_rng(list(seed))
    measured = [
        passage_measurements(
            r,
            noise_relative_to_peak=cfg.noise_relative_to_peak,
            n_noise=cfg.n_noise,
            cutoffs_hz=cutoffs,
            span_samples=span,
            sampling_rate_hz=SAMPLING_RATE_HZ,
            rng=rng,
        )
        for r in records
    ]
    span_m = 20.0
    # The record check expects the crossing window (first axle on to last axle off), so it
    # gets the record without its free-vibration tail.
    flags = np.array(
        [
            check_multiple_presence(
                r.strain_microstrain[:, : r.strain_microstrain.shape[1] - r.tail_samples],
                SAMPLING_RATE_HZ,
                r.speed_m_s,
                r.axle_spacings_m,
                span_m,
            ).multiple_presence
            for r in records
        ]
    )
    return (
        np.stack([m[0] for m in measured]),
        flags,
        np.stack([m[1] for m in measured]),
        np.stack([m[2] for m in measured]),
    )


def _build_pools(
    jobs: list[tuple[str, BridgeState, TrafficDraws, tuple[float | None, ...]]],
    cfg: StudyConfig,
    span: int,
    progress: ProgressBar | None,
) -> dict[tuple[str, str], Pool]:
    tasks = []
    for scen_name, state, draws, cutoffs in jobs:
        for c, start in enumerate(range(0, len(draws), CHUNK)):
            index = np.arange(start, min(start + CHUNK, len(draws)))
            tasks.append(
                (scen_name, state, draws.take(index), (cfg.seed, zlib.crc32(scen_name.encode()), c), cutoffs)
            )
    results: dict[
        int, tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]
    ] = {}
    if cfg.workers > 1:
        context = multiprocessing.get_context("fork")
        with concurrent.futures.ProcessPoolExecutor(cfg.workers, mp_context=context) as pool:
            futures = {
                pool.submit(_chunk_job, t[1], t[2], t[3], cfg, t[4], span): i for i, t in enumerate(tasks)
            }
            for future in concurrent.futures.as_completed(futures):
                results[futures[future]] = future.result()
                if progress is not None:
                    progress.update(tasks[futures[future]][1].key)
    else:
        for i, t in enumerate(tasks):
            results[i] = _chunk_job(t[1], t[2], t[3], cfg, t[4], span)
            if progress is not None:
                progress.update(t[1].key)
    pools: dict[tuple[str, str], Pool] = {}
    for scen_name, state, draws, _ in jobs:
        ids = [i for i, t in enumerate(tasks) if t[0] == scen_name and t[1] == state]
        daf = np.concatenate([results[i][0] for i in ids])  # (n_cross, R, C, S)
        flags = np.concatenate([results[i][1] for i in ids])
        r = daf.shape[1]
        pools[(scen_name, state.key)] = Pool(
            daf=daf.reshape(-1, daf.shape[2], daf.shape[3]),
            speed_m_s=np.repeat(draws.speed_m_s, r),
            temperature_c=np.repeat(draws.temperature_c, r),
            kind=np.repeat(draws.second_kind, r),
            detected=np.repeat(flags, r),
            f1_hz=np.concatenate([results[i][2] for i in ids]).ravel(),
            f1_se_hz=np.concatenate([results[i][3] for i in ids]).ravel(),
        )
    return pools


# --------------------------------------------------------------------------- windows
class _Cells:
    """Per-window cell sums over (sensor, velocity bin) for many windows at once."""

    def __init__(self, bins: NDArray[np.int64], n_bins: int, n_sensors: int) -> None:
        self.bins, self.n_bins, self.n_sensors = bins, n_bins, n_sensors

    def sums(
        self, index: NDArray[np.int64], daf: NDArray[np.float64], weights_t: NDArray[np.float64] | None = None
    ) -> dict[str, NDArray[np.float64]]:
        """index (n_windows, m) into pool rows (-1: excluded); daf (n_pool, n_sensors)."""
        n_win = index.shape[0]
        valid = index >= 0
        rows = np.where(valid, index, 0)
        d = daf[rows]  # (n_win, m, S)
        ok = valid[:, :, None] & np.isfinite(d)
        cell = (
            np.arange(n_win)[:, None, None] * (self.n_sensors * self.n_bins)
            + np.arange(self.n_sensors)[None, None, :] * self.n_bins
            + self.bins[rows][:, :, None]
        )
        flat, values = cell[ok], d[ok]
        size = n_win * self.n_sensors * self.n_bins
        shape = (n_win, self.n_sensors, self.n_bins)
        out: dict[str, NDArray[np.float64]] = {
            "n": np.bincount(flat, minlength=size).reshape(shape).astype(np.float64),
            "s": np.bincount(flat, weights=values, minlength=size).reshape(shape).astype(np.float64),
            "ss": np.bincount(flat, weights=values * values, minlength=size)
            .reshape(shape)
            .astype(np.float64),
        }
        if weights_t is not None:
            t = np.broadcast_to(weights_t[rows][:, :, None], d.shape)[ok]
            out["st"] = np.bincount(flat, weights=t, minlength=size).reshape(shape).astype(np.float64)
            out["stt"] = np.bincount(flat, weights=t * t, minlength=size).reshape(shape).astype(np.float64)
            out["std"] = (
                np.bincount(flat, weights=t * values, minlength=size).reshape(shape).astype(np.float64)
            )
        return out


@dataclass(frozen=True)
class TemperatureGrid:
    """The confounded pool's layout: every vehicle simulated at every grid temperature.

    Pool row of (temperature ``g``, vehicle ``v``, noise draw ``r``):
    ``(g * n_vehicles + v) * n_noise + r``; vehicles ``n_single`` and above carry a second truck.
    """

    temperatures_c: NDArray[np.float64]
    n_single: int
    n_two_truck: int
    n_noise: int
    two_truck_share: float

    @property
    def n_vehicles(self) -> int:
        return self.n_single + self.n_two_truck

    def rows(self, rng: np.random.Generator, temperature_c: NDArray[np.float64]) -> NDArray[np.int64]:
        """Pool rows for passages at ``temperature_c``: the nearest grid temperature, a vehicle
        drawn independently of it (a two-truck one with ``two_truck_share``), a noise draw."""
        step = self.temperatures_c[1] - self.temperatures_c[0] if self.temperatures_c.size > 1 else 1.0
        g = np.clip(np.rint((temperature_c - self.temperatures_c[0]) / step), 0, self.temperatures_c.size - 1)
        vehicle = rng.integers(0, self.n_single, size=temperature_c.shape)
        if self.n_two_truck > 0:
            two = rng.uniform(0.0, 1.0, temperature_c.shape) < self.two_truck_share
            vehicle = np.where(
                two, self.n_single + rng.integers(0, self.n_two_truck, temperature_c.shape), vehicle
            )
        noise = rng.integers(0, self.n_noise, size=temperature_c.shape)
        return ((g.astype(np.int64) * self.n_vehicles + vehicle) * self.n_noise + noise).astype(np.int64)


def _temperature_grid_draws(
    rng: np.random.Generator, cfg: StudyConfig, *periods_c: NDArray[np.float64]
) -> tuple[TrafficDraws, TemperatureGrid]:
    """Traffic rows of the confounded pool: each vehicle at every grid temperature covering
    ``periods_c`` (the passages' temperatures, 0.1 to 99.9 percentiles)."""
    const = Climate(annual_mean_c=REFERENCE_TEMPERATURE_C)
    single = draw_traffic(rng, 1, cfg.confounded_vehicles, climate=const)
    two = draw_traffic(rng, 1, cfg.confounded_two_truck_vehicles, climate=const, multiple_presence_share=1.0)
    vehicles = TrafficDraws(
        **{  # type: ignore[arg-type]
            name: np.concatenate([getattr(single, name), getattr(two, name)])
            for name in TrafficDraws.__dataclass_fields__
            if name != "extra"
        }
    )
    all_c = np.concatenate(periods_c)
    step = cfg.temperature_grid_step_c
    low = step * math.floor(float(np.percentile(all_c, 0.1)) / step)
    high = step * math.ceil(float(np.percentile(all_c, 99.9)) / step)
    temperatures = np.arange(low, high + step / 2, step)
    rows = vehicles.take(np.tile(np.arange(len(vehicles)), temperatures.size))
    draws = replace(rows, temperature_c=np.repeat(temperatures, len(vehicles)))
    grid = TemperatureGrid(temperatures, len(single), len(two), cfg.n_noise, cfg.multiple_presence_share)
    return draws, grid


def _refined(pool: Pool, grid: TemperatureGrid, steps: int) -> tuple[Pool, TemperatureGrid]:
    """The pool at ``steps`` temperatures per simulated step, each vehicle's and noise draw's DAF
    and f1 interpolated linearly between the two simulated temperatures around it.

    Why: passages on a bridge come at any temperature, so a temperature bin holds passages at
    temperatures spread across it, and a baseline and a window from different seasons spread
    differently within a bin. A pool only at the simulated temperatures would hide that.
    Assumed: a passage's DAF is linear in temperature over one simulated step."""
    if steps <= 1 or grid.temperatures_c.size < 2:
        return pool, grid
    n_t, block = grid.temperatures_c.size, grid.n_vehicles * grid.n_noise
    fine_t = np.linspace(grid.temperatures_c[0], grid.temperatures_c[-1], (n_t - 1) * steps + 1)
    position = np.arange(fine_t.size) / steps
    low = np.minimum(position.astype(np.int64), n_t - 2)
    weight = position - low

    def interpolate(values: NDArray[np.float64]) -> NDArray[np.float64]:
        v = values.reshape(n_t, block, *values.shape[1:])
        w = weight.reshape(-1, *([1] * (v.ndim - 1)))
        return ((1.0 - w) * v[low] + w * v[low + 1]).reshape(fine_t.size * block, *values.shape[1:])

    def nearest(values: NDArray[Any]) -> NDArray[Any]:
        v = values.reshape(n_t, block, *values.shape[1:])
        return v[np.rint(position).astype(np.int64)].reshape(fine_t.size * block, *values.shape[1:])

    f1_ok = np.isfinite(pool.f1_hz).reshape(n_t, block)
    both = (f1_ok[low] & f1_ok[low + 1]).reshape(-1)
    refined = Pool(
        daf=interpolate(pool.daf),
        speed_m_s=nearest(pool.speed_m_s),
        temperature_c=np.repeat(fine_t, block),
        kind=nearest(pool.kind),
        detected=nearest(pool.detected),
        f1_hz=np.where(both, interpolate(np.nan_to_num(pool.f1_hz)), np.nan),
        f1_se_hz=np.where(both, interpolate(np.nan_to_num(pool.f1_se_hz)), np.nan),
    )
    return refined, replace(grid, temperatures_c=fine_t)


def _draw_index(
    rng: np.random.Generator,
    pool: Pool,
    n_windows: int,
    m: int,
    targets_c: NDArray[np.float64] | None,
    grid: TemperatureGrid | None = None,
) -> NDArray[np.int64]:
    """Pool rows for ``n_windows`` windows of ``m`` passages, each at a temperature drawn from
    ``targets_c`` on the pool's ``grid`` (or any row, without targets)."""
    if targets_c is None or grid is None:
        return rng.integers(0, pool.daf.shape[0], size=(n_windows, m))
    return grid.rows(rng, targets_c[rng.integers(0, targets_c.size, size=(n_windows, m))])


def _exclude_flagged(index: NDArray[np.int64], pool: Pool, rule: str) -> NDArray[np.int64]:
    if rule == "none":
        return index
    flag = pool.kind > 0 if rule == "vendor" else pool.detected
    return np.where(flag[index], -1, index)


def _mean(s: NDArray[np.float64], n: NDArray[np.float64]) -> NDArray[np.float64]:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / n, np.nan)


@dataclass
class _BinnedBaseline:
    """The baseline in (sensor, velocity bin, temperature bin) cells, each with its own sd."""

    count: NDArray[np.float64]
    mean: NDArray[np.float64]
    cell_sd: NDArray[np.float64]
    calibration: Any
    pooled_sd: NDArray[np.float64] | None = None
    pooled_calibration: Any = None


@dataclass
class _Baseline:
    count: NDArray[np.float64]
    mean: NDArray[np.float64]
    residual_sd: NDArray[np.float64]
    calibration: Any
    temp_model: Any
    calibration_temp: Any
    binned: _BinnedBaseline | None = None


def _binned_baseline(
    cells: _Cells,
    daf: NDArray[np.float64],
    index: NDArray[np.int64],
    m_window: int,
    calibrate: Callable[..., ScoreCalibration],
    with_pooled: bool,
) -> _BinnedBaseline:
    """The temperature-binned baseline, calibrated by `_baseline`'s ``calibrate``;
    ``with_pooled`` adds the sensors' pooled sd and its calibration, for the comparison that
    shows why each cell keeps its own."""
    sums = cells.sums(index[None, :], daf)
    n = sums["n"][0]
    mean, cell_sd = mean_and_std_from_sums(n, sums["s"][0], sums["ss"][0])
    rows = index[index >= 0]
    calibration = calibrate(daf[rows], cells.bins[rows], m_window, per_cell_sd=True)
    if not with_pooled:
        return _BinnedBaseline(n, mean, cell_sd, calibration)
    pooled = calibrate(daf[rows], cells.bins[rows], m_window)
    return _BinnedBaseline(n, mean, cell_sd, calibration, pooled_residual_sd(n, cell_sd), pooled)


def _baseline(
    cfg: StudyConfig,
    cells: _Cells,
    pool: Pool,
    index: NDArray[np.int64],
    cutoff: int,
    m_window: int,
    with_temperature: bool,
    rng_seed: int,
    alpha: float,
    binned_cells: _Cells | None = None,
    with_pooled_binned: bool = False,
) -> _Baseline:
    """The baseline of ``index``'s passages; its calibrations' guards hold the per-window
    false-alarm probability ``alpha``."""
    daf = pool.daf[:, cutoff, :]
    sums = cells.sums(index[None, :], daf, pool.temperature_c if with_temperature else None)
    n, s, ss = sums["n"][0], sums["s"][0], sums["ss"][0]
    mean, cell_sd = mean_and_std_from_sums(n, s, ss)
    sd = pooled_residual_sd(n, cell_sd)
    rows = index[index >= 0]
    calibrate = functools.partial(
        calibrate_score,
        n_pseudo_windows=cfg.pseudo_windows,
        seed=rng_seed,
        false_alarm_probability_per_window=alpha,
    )
    calibration = calibrate(daf[rows], cells.bins[rows], m_window)
    temp_model = calibration_temp = None
    if with_temperature:
        temp_model = fit_temperature_model(n, sums["st"][0], sums["stt"][0], s, sums["std"][0], ss)
        detrended = detrended_daf(daf[rows], pool.temperature_c[rows], cells.bins[rows], temp_model)
        calibration_temp = calibrate(detrended, cells.bins[rows], m_window)
    binned = None
    if binned_cells is not None:
        binned = _binned_baseline(binned_cells, daf, index, m_window, calibrate, with_pooled_binned)
    return _Baseline(n, mean, sd, calibration, temp_model, calibration_temp, binned)


def _window_statistics(
    base: _Baseline,
    cells: _Cells,
    index: NDArray[np.int64],
    pool: Pool,
    cutoff: int,
    groups: list[str],
    statistics: tuple[str, ...],
    chunk: int = 100,
    binned_cells: _Cells | None = None,
) -> dict[str, NDArray[np.float64]]:
    """DI and score of every window (rows of ``index``), summed in chunks to bound memory."""
    out = {name: np.full(index.shape[0], np.nan) for name in statistics}
    daf = pool.daf[:, cutoff, :]
    temperature = pool.temperature_c if "score_T" in statistics else None
    for first in range(0, index.shape[0], chunk):
        if "score_Tb" in out and binned_cells is not None and base.binned is not None:
            b = base.binned
            binned = binned_cells.sums(index[first : first + chunk], daf)
            binned_mean = _mean(binned["s"], binned["n"])
            for name, sd, calibration in (
                ("score_Tb", b.cell_sd, b.calibration),
                ("score_Tp", b.pooled_sd, b.pooled_calibration),
            ):
                if name in out and sd is not None:
                    out[name][first : first + chunk] = damage_scores(
                        binned["n"], binned_mean, b.count, b.mean, sd, groups, calibration
                    ).score
        sums = cells.sums(index[first : first + chunk], daf, temperature)
        if "DI" in out:
            out["DI"][first : first + chunk] = damage_index_windows(
                _mean(sums["s"], sums["n"]), sums["n"], base.mean, base.count, groups
            ).di_percent
        if "score" in out:
            plain = damage_scores(
                sums["n"],
                _mean(sums["s"], sums["n"]),
                base.count,
                base.mean,
                base.residual_sd,
                groups,
                base.calibration,
            )
            out["score"][first : first + chunk] = plain.score
        for j in range(sums["n"].shape[0]):
            w = first + j
            n_w = sums["n"][j]
            mean_w = _mean(sums["s"][j], n_w)
            if "score_T" in out:
                t_w = _mean(sums["st"][j], n_w)
                adjusted, n_eff = temperature_adjusted(n_w, mean_w, t_w, base.count, base.temp_model)
                sc, _ = damage_score(
                    n_w,
                    adjusted,
                    np.where(base.count >= 3, n_eff, 0.0),
                    base.mean,
                    base.temp_model.residual_sd,
                    groups,
                    base.calibration_temp,
                )
                out["score_T"][w] = np.nan if sc.score is None else sc.score
    return out


# --------------------------------------------------------------------------- f1
F1_STATISTICS = ("f1", "f1_T")
"""Window f1 (Hz), plain and temperature-compensated; an alarm is a drop below the threshold."""


@dataclass(frozen=True)
class _F1Baseline:
    """What a baseline tells about f1: its level, its temperature slope and a window's spread."""

    mean_hz: float
    slope_hz_per_c: float
    window_sd_hz: float


def _f1_weights(pool: Pool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Values (0 where missing) and inverse-variance weights (0 where missing) per pool row."""
    ok = np.isfinite(pool.f1_hz) & np.isfinite(pool.f1_se_hz) & (pool.f1_se_hz > 0)
    values = np.where(ok, pool.f1_hz, 0.0)
    weights = np.where(ok, 1.0 / np.where(ok, pool.f1_se_hz, 1.0) ** 2, 0.0)
    return values, weights


def _f1_adjusted(pool: Pool, slope_hz_per_c: float) -> NDArray[np.float64]:
    """Per-passage f1 moved to the reference temperature along the baseline's slope."""
    values, _ = _f1_weights(pool)
    return values - slope_hz_per_c * (pool.temperature_c - REFERENCE_TEMPERATURE_C)


def _f1_window_means(
    index: NDArray[np.int64], values: NDArray[np.float64], weights: NDArray[np.float64], chunk: int = 250
) -> NDArray[np.float64]:
    """Inverse-variance mean f1 of every window (rows of ``index``; -1 excluded), as
    ``app.analysis.f1_window.f1_from_sums`` computes it; NaN for a window with no estimate."""
    out = np.full(index.shape[0], np.nan)
    for first in range(0, index.shape[0], chunk):
        part = index[first : first + chunk]
        valid = part >= 0
        rows = np.where(valid, part, 0)
        w = np.where(valid, weights[rows], 0.0)
        total = w.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[first : first + chunk] = np.where(total > 0, (w * values[rows]).sum(axis=1) / total, np.nan)
    return out


def _f1_baseline(
    pool: Pool,
    base_index: NDArray[np.int64],
    m_window: int,
    n_pseudo: int,
    seed: int,
    with_temperature: bool,
) -> _F1Baseline:
    """The baseline's f1 level, its temperature slope (weighted least squares, 0 without
    temperature) and the sd of a window's f1 about that level.

    The sd is that of ``n_pseudo`` pseudo-windows of ``m_window`` of the baseline's passages,
    widened by ``sqrt(1 + m_window / m_baseline)``: a window is compared with the baseline's
    mean, which has its own sampling error (the prediction interval of a new window's mean)."""
    rows = base_index[base_index >= 0]
    values, weights = _f1_weights(pool)
    w, f, t = weights[rows], values[rows], pool.temperature_c[rows]
    slope = 0.0
    if with_temperature and w.sum() > 0:
        t_mean = float((w * t).sum() / w.sum())
        spread = float((w * (t - t_mean) ** 2).sum())
        if spread > 0:
            slope = float((w * (t - t_mean) * (f - (w * f).sum() / w.sum())).sum() / spread)
    adjusted = _f1_adjusted(pool, slope)
    rng = np.random.default_rng([seed, 12])
    pseudo = rows[rng.integers(0, rows.size, size=(n_pseudo, m_window))]
    means = _f1_window_means(pseudo, adjusted, weights)
    mean = float((weights[rows] * adjusted[rows]).sum() / weights[rows].sum())
    widening = math.sqrt(1.0 + m_window / rows.size)
    return _F1Baseline(mean, slope, widening * float(np.nanstd(means, ddof=1)))


def _f1_statistics(
    base: _F1Baseline, index: NDArray[np.int64], pool: Pool, statistics: tuple[str, ...]
) -> dict[str, NDArray[np.float64]]:
    """Window f1 (``f1``: as measured; ``f1_T``: moved to the reference temperature)."""
    _, weights = _f1_weights(pool)
    out = {}
    if "f1" in statistics:
        out["f1"] = _f1_window_means(index, _f1_adjusted(pool, 0.0), weights)
    if "f1_T" in statistics:
        out["f1_T"] = _f1_window_means(index, _f1_adjusted(pool, base.slope_hz_per_c), weights)
    return out


def _f1_threshold(base: _F1Baseline, alpha: float) -> float:
    """One-sided drop threshold at per-window false-alarm probability ``alpha``: the baseline's
    level minus ``norm.isf(alpha)`` window sds (`_f1_baseline`; a window mean of hundreds of
    estimates is near normal), as the score's threshold is ``norm.isf(alpha)`` of its calibrated
    scale."""
    return base.mean_hz - float(stats.norm.isf(alpha)) * base.window_sd_hz


def _alarms(name: str, values: NDArray[np.float64], threshold: float) -> NDArray[np.bool_]:
    """Windows that alarm: f1 below its threshold (a drop), the DI and the score above theirs."""
    return values < threshold if name in F1_STATISTICS else values > threshold


def _cutoff_label(cutoff: float | None) -> str:
    return "none" if cutoff is None else f"{cutoff:g} Hz"


_EVALUATIONS: list[Callable[[], tuple[list[HealthyRow], list[DetectionRow]]]] = []
"""The evaluations a forked worker runs by index (closures over the pools: not picklable)."""


def _run_evaluation(i: int) -> tuple[list[HealthyRow], list[DetectionRow]]:
    return _EVALUATIONS[i]()


def _run_evaluations(
    evaluations: list[Callable[[], tuple[list[HealthyRow], list[DetectionRow]]]], workers: int
) -> list[tuple[list[HealthyRow], list[DetectionRow]]]:
    """Each evaluation's rows, in order; on ``workers`` forked processes when more than one.

    The evaluations are independent (each seeds its own generator from its label), so the rows
    do not depend on the number of workers."""
    if workers <= 1 or len(evaluations) < 2:
        return [evaluate() for evaluate in evaluations]
    _EVALUATIONS[:] = evaluations
    try:
        context = multiprocessing.get_context("fork")
        with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as executor:
            return list(executor.map(_run_evaluation, range(len(evaluations))))
    finally:
        _EVALUATIONS.clear()


def run_study(cfg: StudyConfig, progress_enabled: bool = True) -> StudyResult:
    """Run the study (module docstring) and return its figures."""
    start = time.monotonic()
    load_start = os.getloadavg()[0]
    timings: dict[str, float] = {}
    rng = np.random.default_rng(cfg.seed)
    healthy_built = scen.build(state_scenario(HEALTHY))
    f1_healthy = healthy_built.f1_hz()
    groups = [s.group for s in healthy_built.sensors]
    span = filter_span_samples(SAMPLING_RATE_HZ, f1_healthy)
    f1 = {HEALTHY.key: f1_healthy}
    for state in REFERENCE_STATES[1:]:
        f1[state.key] = scen.build(state_scenario(state)).f1_hz()
    f1_change = {k: (v / f1_healthy - 1.0) * 100.0 for k, v in f1.items()}
    timings["modal analysis"] = time.monotonic() - start

    # Traffic rows of the pools (shared by the states of a scenario: common random numbers).
    const = Climate(annual_mean_c=REFERENCE_TEMPERATURE_C)
    ref_draws = draw_traffic(rng, 1, cfg.n_crossings, climate=const)
    jobs: list[tuple[str, BridgeState, TrafficDraws, tuple[float | None, ...]]] = [
        ("reference", state, ref_draws, cfg.cutoffs_hz) for state in REFERENCE_STATES
    ]
    conf_draws = grid = None
    period_c: dict[str, NDArray[np.float64]] = {}
    if cfg.confounded:
        for period, first_day in (("baseline", cfg.baseline_first_day), ("windows", cfg.window_first_day)):
            period_c[period] = draw_traffic(
                rng, cfg.days_baseline, cfg.trucks_per_day, climate=cfg.climate, first_day=first_day
            ).temperature_c
        conf_draws, grid = _temperature_grid_draws(rng, cfg, *period_c.values())
        jobs += [("confounded", state, conf_draws, (cfg.cutoff_hz,)) for state in CONFOUNDED_STATES]
    n_tasks = sum(-(-len(d) // CHUNK) for _, _, d, _ in jobs)
    progress = ProgressBar(n_tasks, enabled=progress_enabled)
    t0 = time.monotonic()
    pools = _build_pools(jobs, cfg, span, progress)
    if grid is not None:
        coarse = grid
        for state in CONFOUNDED_STATES:
            pools[("confounded", state.key)], grid = _refined(
                pools[("confounded", state.key)], coarse, REFINE_STEPS
            )
    timings["crossings and DAF"] = time.monotonic() - t0
    n_crossings = sum(len(d) + int(d.multiple_presence.sum()) for _, _, d, _ in jobs)

    t0 = time.monotonic()
    notes: list[str] = []
    all_speeds = np.concatenate([p.speed_m_s for p in pools.values()])
    from app.analysis.binning import velocity_bins

    bins_all = velocity_bins(all_speeds, cfg.velocity_bin_width_m_s)
    lo = int(bins_all.min())
    n_bins = int(bins_all.max()) - lo + 1

    def cells_for(pool: Pool) -> _Cells:
        return _Cells(velocity_bins(pool.speed_m_s, cfg.velocity_bin_width_m_s) - lo, n_bins, len(groups))

    all_temperatures = np.concatenate([p.temperature_c for p in pools.values()])
    t_low = float(all_temperatures.min())
    t_width = cfg.temperature_bin_width_c
    n_t_bins = int(np.floor((float(all_temperatures.max()) - t_low) / t_width + 1e-9)) + 1

    def binned_cells_for(pool: Pool, cells: _Cells) -> _Cells:
        """(sensor, velocity bin x temperature bin) cells of the temperature-binned score, from
        the pool's velocity ``cells``."""
        t_bin = np.floor((pool.temperature_c - t_low) / t_width + 1e-9).astype(np.int64)
        return _Cells(cells.bins * n_t_bins + t_bin, n_bins * n_t_bins, len(groups))

    m_base = cfg.days_baseline * cfg.trucks_per_day

    def evaluate(
        scenario: str,
        label: str,
        states: tuple[BridgeState, ...],
        cutoff_index: int,
        cutoff: float | None,
        statistics: tuple[str, ...],
        base_targets: NDArray[np.float64] | None,
        window_targets: NDArray[np.float64] | None,
        exclusion: str,
        with_temperature: bool,
        healthy_pool_rows: NDArray[np.int64] | None = None,
        false_alarm_check: bool = False,
    ) -> tuple[list[HealthyRow], list[DetectionRow]]:
        healthy_rows: list[HealthyRow] = []
        detection_rows: list[DetectionRow] = []
        hpool = pools[(scenario, HEALTHY.key)]
        if healthy_pool_rows is not None:
            hpool = hpool.take(healthy_pool_rows)
        cells = cells_for(hpool)
        binned_cells = binned_cells_for(hpool, cells) if "score_Tb" in statistics else None
        pool_grid = grid if scenario == "confounded" else None
        local = np.random.default_rng([cfg.seed, cutoff_index, zlib.crc32(label.encode())])
        base_index = _exclude_flagged(
            _draw_index(local, hpool, 1, m_base, base_targets, pool_grid)[0], hpool, exclusion
        )
        for days in cfg.window_days if scenario == "reference" else cfg.confounded_window_days:
            m = days * cfg.trucks_per_day
            m_kept = round(m * (1.0 - (cfg.multiple_presence_share if scenario == "confounded" else 0.0)))
            alpha = days / 365.25
            base = _baseline(
                cfg,
                cells,
                hpool,
                base_index,
                cutoff_index,
                m_kept,
                with_temperature,
                cfg.seed + days,
                alpha,
                binned_cells,
                "score_Tp" in statistics,
            )
            daf_stats = tuple(x for x in statistics if x not in F1_STATISTICS)
            f1_base = _f1_baseline(
                hpool, base_index, m_kept, cfg.pseudo_windows, cfg.seed + days, with_temperature
            )
            h_index = _exclude_flagged(
                _draw_index(local, hpool, cfg.healthy_windows, m, window_targets, pool_grid), hpool, exclusion
            )
            h_stats = _window_statistics(
                base, cells, h_index, hpool, cutoff_index, groups, daf_stats, binned_cells=binned_cells
            )
            h_stats.update(_f1_statistics(f1_base, h_index, hpool, statistics))
            thresholds = {}
            for name, values in h_stats.items():
                v = values[np.isfinite(values)]
                if name in F1_STATISTICS:
                    thr = _f1_threshold(f1_base, alpha)
                elif name == "DI":
                    thr = float(np.quantile(v, 1.0 - alpha))
                else:
                    thr = float(stats.norm.isf(alpha))
                thresholds[name] = thr
                n_fa = int(_alarms(name, v, thr).sum())
                healthy_rows.append(
                    HealthyRow(
                        scenario=label,
                        statistic=name,
                        cutoff=_cutoff_label(cutoff),
                        window_days=days,
                        n_windows=int(v.size),
                        mean=float(v.mean()),
                        sd=float(v.std(ddof=1)),
                        p99=float(np.quantile(v, 0.01 if name in F1_STATISTICS else 0.99)),
                        threshold=thr,
                        false_alarms_per_year=n_fa / max(1, v.size) / alpha,
                        n_false_alarms=n_fa,
                    )
                )
            if false_alarm_check and days == 1 and cfg.false_alarm_windows:
                check_rng = np.random.default_rng([cfg.seed, cutoff_index, zlib.crc32(label.encode()), 1])
                extra = _exclude_flagged(
                    _draw_index(check_rng, hpool, cfg.false_alarm_windows, m, window_targets, pool_grid),
                    hpool,
                    exclusion,
                )
                checked = tuple(x for x in ("score", "score_Tb") if x in daf_stats)
                x_stats = _window_statistics(
                    base, cells, extra, hpool, cutoff_index, groups, checked, binned_cells=binned_cells
                )
                for name, values in x_stats.items():
                    v = values[np.isfinite(values)]
                    n_fa = int(_alarms(name, v, thresholds[name]).sum())
                    healthy_rows.append(
                        HealthyRow(
                            scenario=f"{label}, {FALSE_ALARM_CHECK}",
                            statistic=name,
                            cutoff=_cutoff_label(cutoff),
                            window_days=days,
                            n_windows=int(v.size),
                            mean=float(v.mean()),
                            sd=float(v.std(ddof=1)),
                            p99=float(np.quantile(v, 0.99)),
                            threshold=thresholds[name],
                            false_alarms_per_year=n_fa / max(1, v.size) / alpha,
                            n_false_alarms=n_fa,
                        )
                    )
            for state in states:
                if state.key == HEALTHY.key:
                    continue
                dpool = pools[(scenario, state.key)]
                if healthy_pool_rows is not None:
                    continue
                d_index = _exclude_flagged(
                    _draw_index(local, dpool, cfg.damaged_windows, m, window_targets, pool_grid),
                    dpool,
                    exclusion,
                )
                d_stats = _window_statistics(
                    base, cells, d_index, dpool, cutoff_index, groups, daf_stats, binned_cells=binned_cells
                )
                d_stats.update(_f1_statistics(f1_base, d_index, dpool, statistics))
                for name, values in d_stats.items():
                    v = values[np.isfinite(values)]
                    detection_rows.append(
                        DetectionRow(
                            scenario=label,
                            statistic=name,
                            cutoff=_cutoff_label(cutoff),
                            state=state.key,
                            f1_change_percent=f1_change[state.key],
                            window_days=days,
                            n_windows=int(v.size),
                            mean=float(v.mean()) if v.size else float("nan"),
                            p_detect=float(_alarms(name, v, thresholds[name]).mean())
                            if v.size
                            else float("nan"),
                        )
                    )

        return healthy_rows, detection_rows

    evaluations: list[Callable[[], tuple[list[HealthyRow], list[DetectionRow]]]] = []

    def later(*args: Any, **kwargs: Any) -> None:
        evaluations.append(functools.partial(evaluate, *args, **kwargs))

    for c, cutoff in enumerate(cfg.cutoffs_hz):
        later(
            "reference",
            "reference",
            REFERENCE_STATES,
            c,
            cutoff,
            ("DI", "score", "score_Tb", "f1") if cutoff == cfg.cutoff_hz else ("DI", "score"),
            None,
            None,
            "none",
            False,
            false_alarm_check=cutoff == cfg.cutoff_hz,
        )
    # Pool check: the healthy false-alarm count again on half the reference pool.
    chosen = cfg.cutoffs_hz.index(cfg.cutoff_hz)
    half_rows = np.arange(pools[("reference", HEALTHY.key)].daf.shape[0] // 2)
    later(
        "reference",
        "reference, half pool",
        (HEALTHY,),
        chosen,
        cfg.cutoff_hz,
        ("DI", "score", "f1"),
        None,
        None,
        "none",
        False,
        healthy_pool_rows=half_rows,
    )
    presence_rows: list[PresenceRow] = []
    if cfg.confounded and grid is not None:
        hpool = pools[("confounded", HEALTHY.key)]
        t_base, t_win = period_c["baseline"], period_c["windows"]
        t_all = np.concatenate([t_base, t_win])
        for label, bt, wt, rule, states in (
            ("confounded, same season", t_base, t_base, "vendor", CONFOUNDED_STATES),
            ("confounded, same season, unflagged, record check", t_base, t_base, "detector", (HEALTHY,)),
            ("confounded, same season, unflagged, nothing left out", t_base, t_base, "none", (HEALTHY,)),
            ("confounded, across seasons", t_base, t_win, "vendor", CONFOUNDED_STATES),
            ("confounded, across seasons, baseline spanning both", t_all, t_win, "vendor", CONFOUNDED_STATES),
        ):
            later(
                "confounded",
                label,
                states,
                0,
                cfg.cutoff_hz,
                ("DI", "score", "score_T", "score_Tb", "f1", "f1_T")
                + (("score_Tp",) if label == "confounded, across seasons" else ()),
                bt,
                wt,
                rule,
                True,
                false_alarm_check=label == "confounded, same season",
            )
        for kind, name in ((1, "follower in the same lane"), (2, "truck in the other lane")):
            mask = hpool.kind == kind
            presence_rows.append(
                PresenceRow(
                    name,
                    int(mask.sum() // cfg.n_noise),
                    float(hpool.detected[mask].mean()) if mask.any() else float("nan"),
                )
            )
        single = hpool.kind == 0
        presence_rows.append(
            PresenceRow(
                "single truck (false flags)",
                int(single.sum() // cfg.n_noise),
                float(hpool.detected[single].mean()),
            )
        )
    healthy_rows: list[HealthyRow] = []
    detection_rows: list[DetectionRow] = []
    for healthy, detection in _run_evaluations(evaluations, cfg.workers):
        healthy_rows += healthy
        detection_rows += detection
    timings["windows, DI and score"] = time.monotonic() - t0
    config = asdict(cfg)
    config["climate"] = asdict(cfg.climate)
    return StudyResult(
        config=config,
        f1_hz=f1,
        healthy=tuple(healthy_rows),
        detection=tuple(detection_rows),
        presence=tuple(presence_rows),
        n_crossings=n_crossings,
        elapsed_s=time.monotonic() - start,
        timings_s=timings,
        notes=(
            *notes,
            f"1-min load average {load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end, 2 cores",
        ),
    )
