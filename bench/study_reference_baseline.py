"""The study's own reference baseline against many more windows: its false-alarm rate, not a count.

``shm-sim study`` scores 2,000 healthy one-day windows against one 30-day baseline, and at one
false alarm a year expects 5.5 of them, so its count says little about that baseline's rate
(a Poisson count of 6 fits any rate from 0.4 to 2.4 a year). This script rebuilds the study's
reference pool and baseline exactly (same seeds: ``simulator.study.run``), checks that the
study's own 2,000 windows give the study's count, and then scores ``--windows`` more one-day
windows drawn from the same pool, with the guard (the service's reading) and without it
(``tail_guard=1``). It prints both rates with their 95 % Poisson intervals.

Run: ``.venv/bin/python bench/study_reference_baseline.py [--windows 50000]`` (about a minute).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import zlib
from dataclasses import replace
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy import stats

from app.analysis.binning import velocity_bins
from app.analysis.damage_index import mean_and_std_from_sums
from app.analysis.damage_score import calibrate_score, damage_scores, pooled_residual_sd
from app.analysis.static_estimate import filter_span_samples
from simulator import scenario as scen
from simulator.study.config import HEALTHY, StudyConfig
from simulator.study.engine import state_scenario
from simulator.study.run import SAMPLING_RATE_HZ, _build_pools, _Cells, _draw_index
from simulator.traffic import REFERENCE_TEMPERATURE_C, Climate, draw_traffic

ALPHA = 1.0 / 365.25  # one-day windows, one false alarm a year
BATCH = 500


def _interval(count: int, n: int) -> str:
    low = stats.chi2.ppf(0.025, 2 * count) / 2 if count else 0.0
    high = stats.chi2.ppf(0.975, 2 * count + 2) / 2
    return f"{low / n / ALPHA:.2f}-{high / n / ALPHA:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=int, default=50_000, help="one-day windows beyond the study's")
    args = parser.parse_args()
    cfg = StudyConfig()
    started = time.monotonic()
    # As run_study: the reference draws are the first use of the study's generator.
    rng = np.random.default_rng(cfg.seed)
    draws = draw_traffic(rng, 1, cfg.n_crossings, climate=Climate(annual_mean_c=REFERENCE_TEMPERATURE_C))
    span = filter_span_samples(SAMPLING_RATE_HZ, scen.build(state_scenario(HEALTHY)).f1_hz())
    pool = _build_pools([("reference", HEALTHY, draws, cfg.cutoffs_hz)], cfg, span, None)[
        ("reference", HEALTHY.key)
    ]
    cutoff_index = cfg.cutoffs_hz.index(cfg.cutoff_hz)
    daf = pool.daf[:, cutoff_index, :]
    bins = velocity_bins(pool.speed_m_s, cfg.velocity_bin_width_m_s)
    bins = bins - bins.min()
    cells = _Cells(bins, int(bins.max()) + 1, daf.shape[1])
    groups = [str(s) for s in range(daf.shape[1])]
    m = cfg.trucks_per_day
    local = np.random.default_rng([cfg.seed, cutoff_index, zlib.crc32(b"reference")])
    base_index = _draw_index(local, pool, 1, cfg.days_baseline * m, None)[0]
    sums = cells.sums(base_index[None, :], daf)
    n_b = sums["n"][0]
    mean_b, cell_sd = mean_and_std_from_sums(n_b, sums["s"][0], sums["ss"][0])
    sd_b = pooled_residual_sd(n_b, cell_sd)
    guarded = calibrate_score(
        daf[base_index],
        bins[base_index],
        m,
        n_pseudo_windows=cfg.pseudo_windows,
        seed=cfg.seed + 1,
        false_alarm_probability_per_window=ALPHA,
    )
    readings = {"guarded": guarded, "unguarded": replace(guarded, tail_guard=1.0)}
    threshold = float(stats.norm.isf(ALPHA))

    def alarms(index: np.ndarray) -> dict[str, int]:
        counts = dict.fromkeys(readings, 0)
        for first in range(0, index.shape[0], BATCH):
            w = cells.sums(index[first : first + BATCH], daf)
            with np.errstate(invalid="ignore", divide="ignore"):
                w_mean = np.where(w["n"] > 0, w["s"] / w["n"], np.nan)
            for name, calibration in readings.items():
                score = damage_scores(w["n"], w_mean, n_b, mean_b, sd_b, groups, calibration).score
                counts[name] += int((score > threshold).sum())
        return counts

    study = alarms(_draw_index(local, pool, cfg.healthy_windows, m, None))
    more = alarms(np.random.default_rng([cfg.seed, 99]).integers(0, daf.shape[0], (args.windows, m)))
    print(
        f"study's reference baseline ({cfg.cutoff_hz:g} Hz, {cfg.days_baseline} days x {m} trucks), guard"
        f" {guarded.tail_guard:.4f}; the study's {cfg.healthy_windows} one-day windows: guarded"
        f" {study['guarded']}, unguarded {study['unguarded']} false alarms"
    )
    for name, count in more.items():
        print(
            f"{args.windows} more windows, {name}: {count} false alarms = {count / args.windows / ALPHA:.2f}/yr"
            f" (95 % {_interval(count, args.windows)}/yr)"
        )
    print(f"{time.monotonic() - started:.0f} s; 1-min load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
