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
the same season as the baseline (``same_season``) and in the other (``across_seasons``). Pools
cover both periods' temperatures and a passage at temperature ``T`` is drawn among the pool's
passages nearest to ``T`` (a neighbourhood of ~10 crossings). Flagged multiple-presence passages
are left out by default; the score is computed plain and temperature-compensated
(:mod:`app.analysis.temperature`).
"""

from __future__ import annotations

import concurrent.futures
import math
import multiprocessing
import os
import time
import zlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from app.analysis.damage_index import damage_index
from app.analysis.damage_score import calibrate_score, damage_score, pooled_residual_sd
from app.analysis.presence import check_multiple_presence
from app.analysis.static_estimate import filter_span_samples
from app.analysis.temperature import detrended_daf, fit_temperature_model, temperature_adjusted
from simulator import scenario as scen
from simulator.progress import ProgressBar
from simulator.study.config import CONFOUNDED_STATES, HEALTHY, REFERENCE_STATES, StudyConfig
from simulator.study.engine import BridgeState, passage_measurements, simulate_passages, state_scenario
from simulator.study.results import DetectionRow, HealthyRow, PresenceRow, StudyResult
from simulator.traffic import REFERENCE_TEMPERATURE_C, Climate, TrafficDraws, draw_traffic

__all__ = ["Pool", "run_study"]

SAMPLING_RATE_HZ = 1000.0
CHUNK = 30
NEIGHBOURHOOD_CROSSINGS = 10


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


def _draw_index(
    rng: np.random.Generator, pool: Pool, n_windows: int, m: int, targets_c: NDArray[np.float64] | None
) -> NDArray[np.int64]:
    """Pool rows for ``n_windows`` windows of ``m`` passages (temperature-matched if targets)."""
    n = pool.daf.shape[0]
    if targets_c is None:
        return rng.integers(0, n, size=(n_windows, m))
    order = np.argsort(pool.temperature_c, kind="stable")
    sorted_t = pool.temperature_c[order]
    width = max(1, NEIGHBOURHOOD_CROSSINGS * int(n / max(1, np.unique(pool.temperature_c).size)))
    t = targets_c[rng.integers(0, targets_c.size, size=(n_windows, m))]
    centre = np.searchsorted(sorted_t, t)
    pick = np.clip(centre + rng.integers(-width // 2, width - width // 2, size=t.shape), 0, n - 1)
    return order[pick]


def _exclude_flagged(index: NDArray[np.int64], pool: Pool, rule: str) -> NDArray[np.int64]:
    if rule == "none":
        return index
    flag = pool.kind > 0 if rule == "vendor" else pool.detected
    return np.where(flag[index], -1, index)


def _mean(s: NDArray[np.float64], n: NDArray[np.float64]) -> NDArray[np.float64]:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / n, np.nan)


@dataclass
class _Baseline:
    count: NDArray[np.float64]
    mean: NDArray[np.float64]
    residual_sd: NDArray[np.float64]
    calibration: Any
    temp_model: Any
    calibration_temp: Any


def _baseline(
    cfg: StudyConfig,
    cells: _Cells,
    pool: Pool,
    index: NDArray[np.int64],
    cutoff: int,
    m_window: int,
    with_temperature: bool,
    rng_seed: int,
) -> _Baseline:
    daf = pool.daf[:, cutoff, :]
    sums = cells.sums(index[None, :], daf, pool.temperature_c if with_temperature else None)
    n, s, ss = sums["n"][0], sums["s"][0], sums["ss"][0]
    mean = _mean(s, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.where(n >= 2, (ss - s * mean) / (n - 1.0), np.nan)
    sd = pooled_residual_sd(n, np.sqrt(np.maximum(var, 0.0)))
    rows = index[index >= 0]
    calibration = calibrate_score(
        daf[rows], cells.bins[rows], m_window, n_pseudo_windows=cfg.pseudo_windows, seed=rng_seed
    )
    temp_model = calibration_temp = None
    if with_temperature:
        temp_model = fit_temperature_model(n, sums["st"][0], sums["stt"][0], s, sums["std"][0], ss)
        detrended = detrended_daf(daf[rows], pool.temperature_c[rows], cells.bins[rows], temp_model)
        calibration_temp = calibrate_score(
            detrended, cells.bins[rows], m_window, n_pseudo_windows=cfg.pseudo_windows, seed=rng_seed
        )
    return _Baseline(n, mean, sd, calibration, temp_model, calibration_temp)


def _window_statistics(
    base: _Baseline,
    cells: _Cells,
    index: NDArray[np.int64],
    pool: Pool,
    cutoff: int,
    groups: list[str],
    statistics: tuple[str, ...],
    chunk: int = 100,
) -> dict[str, NDArray[np.float64]]:
    """DI and score of every window (rows of ``index``), summed in chunks to bound memory."""
    out = {name: np.full(index.shape[0], np.nan) for name in statistics}
    daf = pool.daf[:, cutoff, :]
    temperature = pool.temperature_c if "score_T" in statistics else None
    for first in range(0, index.shape[0], chunk):
        sums = cells.sums(index[first : first + chunk], daf, temperature)
        for j in range(sums["n"].shape[0]):
            w = first + j
            n_w = sums["n"][j]
            mean_w = _mean(sums["s"][j], n_w)
            if "DI" in out:
                di = damage_index(mean_w, n_w, base.mean, base.count, groups).di_percent
                out["DI"][w] = np.nan if di is None else di
            if "score" in out:
                sc, _ = damage_score(
                    n_w, mean_w, base.count, base.mean, base.residual_sd, groups, base.calibration
                )
                out["score"][w] = np.nan if sc.score is None else sc.score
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
    conf_draws = None
    if cfg.confounded:
        half = cfg.n_crossings // 2
        days = max(1, cfg.days_baseline)
        a = draw_traffic(
            rng,
            days,
            max(1, half // days),
            climate=cfg.climate,
            first_day=cfg.baseline_first_day,
            multiple_presence_share=cfg.multiple_presence_share,
        )
        b = draw_traffic(
            rng,
            days,
            max(1, half // days),
            climate=cfg.climate,
            first_day=cfg.window_first_day,
            multiple_presence_share=cfg.multiple_presence_share,
        )
        conf_draws = TrafficDraws(
            **{  # type: ignore[arg-type]
                name: np.concatenate([getattr(a, name), getattr(b, name)])
                for name in TrafficDraws.__dataclass_fields__
                if name != "extra"
            }
        )
        jobs += [("confounded", state, conf_draws, (cfg.cutoff_hz,)) for state in CONFOUNDED_STATES]
    n_tasks = sum(-(-len(d) // CHUNK) for _, _, d, _ in jobs)
    progress = ProgressBar(n_tasks, enabled=progress_enabled)
    t0 = time.monotonic()
    pools = _build_pools(jobs, cfg, span, progress)
    timings["crossings and DAF"] = time.monotonic() - t0
    n_crossings = sum(len(d) + int(d.multiple_presence.sum()) for _, _, d, _ in jobs)

    t0 = time.monotonic()
    healthy_rows: list[HealthyRow] = []
    detection_rows: list[DetectionRow] = []
    notes: list[str] = []
    all_speeds = np.concatenate([p.speed_m_s for p in pools.values()])
    from app.analysis.binning import velocity_bins

    bins_all = velocity_bins(all_speeds, cfg.velocity_bin_width_m_s)
    lo = int(bins_all.min())
    n_bins = int(bins_all.max()) - lo + 1

    def cells_for(pool: Pool) -> _Cells:
        return _Cells(velocity_bins(pool.speed_m_s, cfg.velocity_bin_width_m_s) - lo, n_bins, len(groups))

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
    ) -> None:
        hpool = pools[(scenario, HEALTHY.key)]
        if healthy_pool_rows is not None:
            hpool = hpool.take(healthy_pool_rows)
        cells = cells_for(hpool)
        local = np.random.default_rng([cfg.seed, cutoff_index, zlib.crc32(label.encode())])
        base_index = _exclude_flagged(_draw_index(local, hpool, 1, m_base, base_targets)[0], hpool, exclusion)
        for days in cfg.window_days:
            m = days * cfg.trucks_per_day
            m_kept = round(m * (1.0 - (cfg.multiple_presence_share if scenario == "confounded" else 0.0)))
            base = _baseline(
                cfg, cells, hpool, base_index, cutoff_index, m_kept, with_temperature, cfg.seed + days
            )
            daf_stats = tuple(x for x in statistics if x not in F1_STATISTICS)
            f1_base = _f1_baseline(
                hpool, base_index, m_kept, cfg.pseudo_windows, cfg.seed + days, with_temperature
            )
            alpha = days / 365.25
            h_index = _exclude_flagged(
                _draw_index(local, hpool, cfg.healthy_windows, m, window_targets), hpool, exclusion
            )
            h_stats = _window_statistics(base, cells, h_index, hpool, cutoff_index, groups, daf_stats)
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
            for state in states:
                if state.key == HEALTHY.key:
                    continue
                dpool = pools[(scenario, state.key)]
                if healthy_pool_rows is not None:
                    continue
                d_index = _exclude_flagged(
                    _draw_index(local, dpool, cfg.damaged_windows, m, window_targets), dpool, exclusion
                )
                d_stats = _window_statistics(base, cells, d_index, dpool, cutoff_index, groups, daf_stats)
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

    for c, cutoff in enumerate(cfg.cutoffs_hz):
        evaluate(
            "reference",
            "reference",
            REFERENCE_STATES,
            c,
            cutoff,
            ("DI", "score", "f1") if cutoff == cfg.cutoff_hz else ("DI", "score"),
            None,
            None,
            "none",
            False,
        )
    # Pool check: the healthy false-alarm count again on half the reference pool.
    chosen = cfg.cutoffs_hz.index(cfg.cutoff_hz)
    half_rows = np.arange(pools[("reference", HEALTHY.key)].daf.shape[0] // 2)
    evaluate(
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
    if cfg.confounded and conf_draws is not None:
        hpool = pools[("confounded", HEALTHY.key)]
        n_half = cfg.days_baseline * max(1, (cfg.n_crossings // 2) // max(1, cfg.days_baseline)) * cfg.n_noise
        t_base = hpool.temperature_c[:n_half]
        t_win = hpool.temperature_c[n_half:]
        t_all = hpool.temperature_c
        for label, bt, wt, rule, states in (
            ("confounded, same season", t_base, t_base, "vendor", CONFOUNDED_STATES),
            ("confounded, same season, unflagged, record check", t_base, t_base, "detector", (HEALTHY,)),
            ("confounded, same season, unflagged, nothing left out", t_base, t_base, "none", (HEALTHY,)),
            ("confounded, across seasons", t_base, t_win, "vendor", CONFOUNDED_STATES),
            ("confounded, across seasons, baseline spanning both", t_all, t_win, "vendor", CONFOUNDED_STATES),
        ):
            evaluate(
                "confounded",
                label,
                states,
                0,
                cfg.cutoff_hz,
                ("DI", "score", "score_T", "f1", "f1_T"),
                bt,
                wt,
                rule,
                True,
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
