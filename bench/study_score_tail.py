"""Does the damage score hold its false-alarm rate? Many windows against several baselines (issue 8).

The study's 2,000 healthy windows per setting share one baseline and expect 5.5 false alarms a
year's worth at the one-a-year threshold, so a count of 7 or 8 says little. This script asks
the question with more power, in the study's reference setting (10 Hz pre-filter, 300 trucks a
day, 30-day baseline, ``simulator.study``'s pool of crossings): for each of ``--baselines``
baselines drawn from the pool it calibrates the score on the baseline's own passages
(``app.analysis.damage_score.calibrate_score``), scores ``--windows`` one-day windows, and
counts those over ``norm.isf(1/365.25)``, reading ``Q`` with three cumulants and the guard (the
service's), with three cumulants and no guard (``tail_guard=1``, the plug-in reading) and with
two (``third_cumulant=None``, Satterthwaite, no guard), at ``--pseudo-windows`` pseudo-windows.
It prints each baseline's counts and the totals as false alarms per year (target 1), and how
many baselines exceed the stated rate (the guard aims at no more than 1 in 10). The pool's
crossings are split into ``--pools`` disjoint pools, so pool size can be varied too.

Run: ``.venv/bin/python bench/study_score_tail.py [--crossings 700 --pools 1 --baselines 4
--windows 10000 --pseudo-windows 2000]`` (the study's pool simulation takes most of the time).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy import stats

from app.analysis.binning import velocity_bins
from app.analysis.damage_index import mean_and_std_from_sums
from app.analysis.damage_score import GUARD_CONFIDENCE, calibrate_score, damage_scores, pooled_residual_sd
from app.analysis.static_estimate import filter_span_samples
from simulator import scenario as scen
from simulator.study.config import DEFAULT_CUTOFF_HZ, HEALTHY, StudyConfig
from simulator.study.engine import state_scenario
from simulator.study.run import SAMPLING_RATE_HZ, _build_pools, _Cells, _mean
from simulator.traffic import REFERENCE_TEMPERATURE_C, Climate, draw_traffic

TRUCKS_PER_DAY = 300
BASELINE_PASSAGES = 30 * TRUCKS_PER_DAY


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crossings", type=int, default=700, help="crossings simulated (all pools)")
    parser.add_argument("--pools", type=int, default=1, help="disjoint pools the crossings are split into")
    parser.add_argument("--baselines", type=int, default=4, help="baselines per pool")
    parser.add_argument("--windows", type=int, default=10_000, help="one-day windows per baseline")
    parser.add_argument("--pseudo-windows", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--guard-confidence",
        type=float,
        action="append",
        help=f"guard confidences to compare (repeatable; default {GUARD_CONFIDENCE}, the service's)",
    )
    args = parser.parse_args()

    cfg = StudyConfig(seed=args.seed, cutoffs_hz=(DEFAULT_CUTOFF_HZ,), cutoff_hz=DEFAULT_CUTOFF_HZ)
    span = filter_span_samples(SAMPLING_RATE_HZ, scen.build(state_scenario(HEALTHY)).f1_hz())
    draws = draw_traffic(
        np.random.default_rng([args.seed, 77]),
        1,
        args.crossings,
        climate=Climate(annual_mean_c=REFERENCE_TEMPERATURE_C),
    )
    started = time.monotonic()
    pool = _build_pools([("reference", HEALTHY, draws, (DEFAULT_CUTOFF_HZ,))], cfg, span, None)[
        ("reference", HEALTHY.key)
    ]
    pool_s = time.monotonic() - started
    daf = pool.daf[:, 0, :]
    bins = velocity_bins(pool.speed_m_s, cfg.velocity_bin_width_m_s)
    bins = bins - bins.min()
    n_bins, n_sensors = int(bins.max()) + 1, daf.shape[1]
    groups = [str(s) for s in range(n_sensors)]
    alpha = 1.0 / 365.25
    threshold = float(stats.norm.isf(alpha))
    rows_per_pool = daf.shape[0] // args.pools
    print(
        f"{args.crossings} crossings x {cfg.n_noise} noise draws in {pool_s:.0f} s, {args.pools} pool(s),"
        f" {args.baselines} baselines each, {args.windows} one-day windows per baseline,"
        f" {args.pseudo_windows} pseudo-windows; threshold {threshold:.3f}"
    )
    confidences = args.guard_confidence or [GUARD_CONFIDENCE]
    guarded_names = [f"guarded {c:g}" for c in confidences]
    totals = dict.fromkeys([*guarded_names, "three", "two"], 0)
    over_stated = dict.fromkeys(totals, 0)
    baseline_rates: dict[str, list[float]] = {name: [] for name in totals}
    n_scored = 0
    for p in range(args.pools):
        rows = np.arange(p * rows_per_pool, (p + 1) * rows_per_pool)
        cells = _Cells(bins[rows], n_bins, n_sensors)
        d = daf[rows]
        for b in range(args.baselines):
            rng = np.random.default_rng([args.seed, p, b])
            base = rng.integers(0, rows.size, BASELINE_PASSAGES)
            sums = cells.sums(base[None, :], d)
            n_b = sums["n"][0]
            mean_b, cell_sd = mean_and_std_from_sums(n_b, sums["s"][0], sums["ss"][0])
            sd_b = pooled_residual_sd(n_b, cell_sd)
            guarded = {
                name: calibrate_score(
                    d[base],
                    cells.bins[base],
                    TRUCKS_PER_DAY,
                    n_pseudo_windows=args.pseudo_windows,
                    seed=b,
                    guard_confidence=c,
                )
                for name, c in zip(guarded_names, confidences, strict=True)
            }
            three = replace(guarded[guarded_names[0]], tail_guard=1.0)
            two = replace(three, third_cumulant=None)
            counts = dict.fromkeys(totals, 0)
            for first in range(0, args.windows, 250):
                index = rng.integers(0, rows.size, (min(250, args.windows - first), TRUCKS_PER_DAY))
                w = cells.sums(index, d)
                w_mean = _mean(w["s"], w["n"])
                for name, calibration in (*guarded.items(), ("three", three), ("two", two)):
                    scores = damage_scores(w["n"], w_mean, n_b, mean_b, sd_b, groups, calibration).score
                    counts[name] += int((scores > threshold).sum())
            for name in totals:
                totals[name] += counts[name]
                over_stated[name] += counts[name] > args.windows * alpha
                baseline_rates[name].append(counts[name] / args.windows / alpha)
            n_scored += args.windows
            print(
                f"pool {p} baseline {b}: mean_z2 {three.mean_z2:.3f}, dispersion {three.dispersion:.2f},"
                f" third cumulant {three.third_cumulant:.1f} (two-moment implied"
                f" {three.dispersion**2 / three.mean_z2:.1f}), guards"
                f" {', '.join(f'{g.tail_guard:.4f}' for g in guarded.values())}; false alarms "
                + ", ".join(f"{name} {count}" for name, count in counts.items())
                + f" of {args.windows} (stated rate: {args.windows * alpha:.1f})",
                flush=True,
            )
    per_year = {name: count / n_scored / alpha for name, count in totals.items()}
    n_baselines = args.pools * args.baselines
    names = {**{n: n for n in guarded_names}, "three": "three cumulants unguarded", "two": "two unguarded"}
    print(
        "total: "
        + ", ".join(
            f"{label} {totals[n]} of {n_scored} = {per_year[n]:.2f}/yr ({over_stated[n]} of {n_baselines}"
            f" baselines over the stated rate; single baselines {min(baseline_rates[n]):.2f}"
            f" to {max(baseline_rates[n]):.2f}/yr)"
            for n, label in names.items()
        )
        + f"; expected at the stated rate: {n_scored * alpha:.0f}, 1.00/yr;"
        f" 1-min load average {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
