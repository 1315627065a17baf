"""The pre-filter alone: `lowpass_zero_phase` against scipy's `sosfiltfilt`, 15 x 2,000 samples.

Prints the median CPU per passage (15 gauges x 2,000 samples at 1 kHz, 10 Hz cut-off) of:
scipy.signal.sosfiltfilt with a cached design (the baseline), `lowpass_zero_phase` (the same
steps with the initial state cached too; equal bit for bit, `tests/analysis/test_prefilter.py`),
one `sosfilt` pass (the floor: a zero-phase filter needs two), and `analyse_passage` with and
without the filter, with the 1-minute load average. Issue 8 sets no target for the filter's
cost; this shows what it is and how close it comes to one `sosfilt` pass.
Run: .venv/bin/python bench/bench_prefilter.py
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import scipy.signal

from app.analysis.passage import analyse_passage
from app.analysis.prefilter import lowpass_zero_phase

RATE_HZ, CUTOFF_HZ, F1_HZ = 1000.0, 10.0, 4.24
SPACINGS_M = [3.6, 6.1, 1.3, 1.3]


def median_cpu_ms(call: Callable[[], object], n: int = 200, repeat: int = 5) -> float:
    call()
    runs = []
    for _ in range(repeat):
        cpu = time.process_time()
        for _ in range(n):
            call()
        runs.append((time.process_time() - cpu) / n * 1e3)
    return statistics.median(runs)


def main() -> None:
    strain = np.random.default_rng(0).standard_normal((15, 2000)).cumsum(axis=1)
    sos = scipy.signal.butter(4, CUTOFF_HZ, fs=RATE_HZ, output="sos")
    load_before = os.getloadavg()[0]
    rows = [
        (
            "scipy sosfiltfilt, cached design (baseline)",
            lambda: scipy.signal.sosfiltfilt(sos, strain, axis=-1),
        ),
        (
            "lowpass_zero_phase (cached design and state)",
            lambda: lowpass_zero_phase(strain, RATE_HZ, CUTOFF_HZ),
        ),
        ("one sosfilt pass (half the floor)", lambda: scipy.signal.sosfilt(sos, strain, axis=-1)),
        (
            "analyse_passage, no filter",
            lambda: analyse_passage(strain, RATE_HZ, F1_HZ, 20.0, 0.3, SPACINGS_M),
        ),
        (
            f"analyse_passage, {CUTOFF_HZ:g} Hz pre-filter",
            lambda: analyse_passage(
                strain, RATE_HZ, F1_HZ, 20.0, 0.3, SPACINGS_M, prefilter_cutoff_hz=CUTOFF_HZ
            ),
        ),
    ]
    figures = [(label, median_cpu_ms(call)) for label, call in rows]
    print(
        f"15 x 2,000 samples, 1-minute load {load_before:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    for label, ms in figures:
        print(f"  {label:<48} {ms:7.3f} ms CPU/passage")
    print(f"  filter's share of the analysis: +{figures[4][1] - figures[3][1]:.3f} ms")


if __name__ == "__main__":
    main()
