"""Is a passage's DAF a function of the speed parameter ``v / f1`` alone? (issue 8, seasons)

If temperature acted on the DAF only through ``f1`` in the speed parameter ``v / (2 f1 L)``,
binning passages by an effective speed ``v * f1_ref / f1(T)`` would make a spring baseline serve
summer windows. This script tests that premise directly, noise-free and with common random
numbers: the same trucks (payload, lateral position, road) cross the healthy deck at 15 degC,
at 5 and 25 degC at the same speed, and at 5 and 25 degC at the speed with the same speed
parameter as at 15 degC (``v * f1(T) / f1(15)``), with the static estimate's span from the
registered f1 (the service's) and from ``f1(T)``; beside them, the 10 % part-through crack at
15 degC. Each row prints the change of every gauge's DAF against 15 degC, averaged over the
trucks (the shift a cell would see), and its rms over trucks and gauges. The DAFs are measured
as the study does (10 Hz zero-phase pre-filter, moving-average static estimate).

Run: ``.venv/bin/python bench/study_speed_parameter.py [--trucks 60]``
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from numpy.typing import NDArray

from app.analysis.static_estimate import filter_span_samples
from simulator import scenario as scen
from simulator.study.config import DAMAGED, DEFAULT_CUTOFF_HZ, HEALTHY
from simulator.study.engine import BridgeState, passage_dafs, simulate_passages, state_scenario
from simulator.traffic import REFERENCE_TEMPERATURE_C, Climate, TrafficDraws, draw_traffic, stiffness_scale

SAMPLING_RATE_HZ = 1000.0


def _dafs(state: BridgeState, draws: TrafficDraws, span_f1_hz: float) -> NDArray[np.float64]:
    span = filter_span_samples(SAMPLING_RATE_HZ, span_f1_hz)
    rng = np.random.default_rng(0)
    return np.array(
        [
            passage_dafs(
                r,
                noise_relative_to_peak=0.0,
                n_noise=1,
                cutoffs_hz=(DEFAULT_CUTOFF_HZ,),
                span_samples=span,
                sampling_rate_hz=SAMPLING_RATE_HZ,
                rng=rng,
            )[0, 0]
            for r in simulate_passages(state, draws)
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trucks", type=int, default=60)
    args = parser.parse_args()
    n = args.trucks
    base = draw_traffic(
        np.random.default_rng(3), 1, n, climate=Climate(annual_mean_c=REFERENCE_TEMPERATURE_C)
    )
    f1_hz = scen.build(state_scenario(HEALTHY)).f1_hz()

    def ratio(temperature_c: float) -> float:  # f1(T) / f1(15 degC), f1 ~ sqrt(E(T))
        return float(np.sqrt(stiffness_scale(temperature_c)))

    def at(temperature_c: float, speed_scale: float = 1.0) -> TrafficDraws:
        return replace(base, temperature_c=np.full(n, temperature_c), speed_m_s=base.speed_m_s * speed_scale)

    reference = _dafs(HEALTHY, at(REFERENCE_TEMPERATURE_C), f1_hz)
    cases = {
        "5 degC, same speed": _dafs(HEALTHY, at(5.0), f1_hz),
        "25 degC, same speed": _dafs(HEALTHY, at(25.0), f1_hz),
        "5 degC, same speed parameter": _dafs(HEALTHY, at(5.0, ratio(5.0)), f1_hz),
        "25 degC, same speed parameter": _dafs(HEALTHY, at(25.0, ratio(25.0)), f1_hz),
        "25 degC, same speed parameter, span f1(T)": _dafs(
            HEALTHY, at(25.0, ratio(25.0)), f1_hz * ratio(25.0)
        ),
        "crack part_through_1_10, 15 degC": _dafs(DAMAGED[0], at(REFERENCE_TEMPERATURE_C), f1_hz),
    }
    print(
        f"{n} trucks, noise-free, {DEFAULT_CUTOFF_HZ:g} Hz pre-filter; f1(5)/f1(15) = {ratio(5.0):.5f},"
        f" f1(25)/f1(15) = {ratio(25.0):.5f}; 1-min load average {os.getloadavg()[0]:.1f}"
    )
    print("DAF change against 15 degC, x 1e-3: per gauge (mean over trucks) | mean |per gauge| | rms")
    for name, daf in cases.items():
        change = (daf - reference) * 1e3
        per_gauge = change.mean(axis=0)
        print(
            f"{name:44s} {np.array2string(per_gauge, precision=1, max_line_width=200)}"
            f" | {np.abs(per_gauge).mean():.2f} | {np.sqrt((change**2).mean()):.2f}"
        )


if __name__ == "__main__":
    main()
