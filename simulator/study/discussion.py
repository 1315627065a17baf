"""The prose of docs/detection.md, with the figures it quotes taken from the result."""

from __future__ import annotations

import math

from scipy import stats

from simulator.study.formats import days_to_detection
from simulator.study.results import FALSE_ALARM_CHECK, DetectionRow, HealthyRow, StudyResult

__all__ = ["discussion"]


def _h(result: StudyResult, scenario: str, statistic: str, cutoff: str, days: int) -> HealthyRow | None:
    for h in result.healthy:
        if (h.scenario, h.statistic, h.cutoff, h.window_days) == (scenario, statistic, cutoff, days):
            return h
    return None


def _d(result: StudyResult, scenario: str, statistic: str, cutoff: str, state: str) -> list[DetectionRow]:
    return [
        d
        for d in result.detection
        if (d.scenario, d.statistic, d.cutoff, d.state) == (scenario, statistic, cutoff, state)
    ]


def _p(rows: list[DetectionRow], days: int) -> str:
    for r in rows:
        if r.window_days == days:
            return f"{r.p_detect:.2f}"
    return "n/a"


def _mean1(rows: list[DetectionRow]) -> str:
    """The one-day mean of a detection row set, or n/a."""
    return next((f"{r.mean:.2f}" for r in rows if r.window_days == 1), "n/a")


def _pf(p: float | None) -> str:
    return "n/a" if p is None else f"{p:.2f}"


def _fa(h: HealthyRow | None) -> str:
    if h is None:
        return "n/a"
    return f"{h.false_alarms_per_year:.2f}/yr ({h.n_false_alarms} of {h.n_windows})"


def _ms(h: HealthyRow | None, digits: int = 2) -> str:
    return "n/a" if h is None else f"{h.mean:.{digits}f} ± {h.sd:.{digits}f}"


def _interval(h: HealthyRow | None) -> str:
    """Exact Poisson 95 % interval of the false-alarm rate per year."""
    if h is None or h.n_windows == 0:
        return "n/a"
    k = h.n_false_alarms
    lo = stats.chi2.ppf(0.025, 2 * k) / 2 if k else 0.0
    hi = stats.chi2.ppf(0.975, 2 * k + 2) / 2
    per_year = h.false_alarms_per_year / k if k else 365.25 / h.window_days / h.n_windows
    return f"{lo * per_year:.2f}-{hi * per_year:.2f}/yr"


def _met(ok: bool | None) -> str:
    return "n/a" if ok is None else ("**met**" if ok else "**not met**")


def _f1_sd(h: HealthyRow | None) -> str:
    return "n/a" if h is None else f"{h.mean:.4f} ± {h.sd:.4f} Hz, sd {100 * h.sd / h.mean:.3f} %"


def _f1_mean_change(h: HealthyRow | None, reference_hz: float) -> str:
    return "n/a" if h is None else f"{h.mean:.4f} Hz ({100 * (h.mean / reference_hz - 1):+.2f} %)"


def _f1_paragraphs(result: StudyResult, chosen: str) -> list[str]:
    """The f1 findings (issue 12): its spread, threshold, detection and what temperature does."""
    ref, same, across = "reference", "confounded, same season", "confounded, across seasons"
    f1_modal = result.f1_hz["healthy"]
    day = _h(result, ref, "f1", chosen, 1)
    states = ("part_through_1_10", "full_through_10", "part_through_1_30", "full_through_30")
    detect = "; ".join(
        f"{state}: f1 P = {_p(_d(result, ref, 'f1', chosen, state), 1)}, score P ="
        f" {_p(_d(result, ref, 'score', chosen, state), 1)}"
        for state in states
    )
    same_f, same_t = _h(result, same, "f1", chosen, 1), _h(result, same, "f1_T", chosen, 1)
    across_f, across_t = _h(result, across, "f1", chosen, 1), _h(result, across, "f1_T", chosen, 1)
    explained = left = "n/a"
    if same_f and same_t and across_f and across_t:
        seasonal = across_f.mean - same_f.mean
        residual = across_t.mean - same_t.mean
        if seasonal:
            explained = f"{100 * (1 - residual / seasonal):.0f} %"
        left = f"{100 * residual / same_t.mean:+.3f} % ({residual / across_t.sd:+.1f} window sds)"
    span_t = _h(result, "confounded, across seasons, baseline spanning both", "f1_T", chosen, 1)
    fails = across_t is not None and across_t.false_alarms_per_year > 1.0
    verdict = (
        "is beyond a window's spread and the compensated f1 alarms across seasons: the slope is"
        " fitted over the spring baseline's temperatures and extrapolated ~15 °C, and sqrt(E(T)) is"
        " not a line. So a one-season baseline does not calibrate f1 across seasons either"
        if fails
        else "keeps the compensated f1's false-alarm rate at the target across seasons in this run"
    )
    part_across = {
        name: _p(_d(result, across, name, chosen, "part_through_1_10"), 1) for name in ("f1", "f1_T")
    }
    return [
        "**f1 from the passages' free vibration (issue 12).** Every record runs on 2 s after the last"
        " axle leaves (the bridge's free vibration, computed by the simulator); the service's estimator"
        " (`app.analysis.f1.estimate_f1`, tail from `tail_start_index`) gives each noisy passage its f1"
        " and standard error from the raw record (no pre-filter), and a window's f1 is the"
        " inverse-variance mean of its passages' estimates, as `app.analysis.f1_window` keeps it (not"
        " the median). Its alarm is a drop: threshold = the baseline's f1 minus norm.isf(L/365.25)"
        f" times the sd of {result.config['pseudo_windows']} pseudo-windows drawn from the baseline's own"
        " passages, widened by sqrt(1 + n_window / n_baseline) for the baseline mean's own error (a"
        " prediction interval), so the same per-window false-alarm probability as the score's, fixed"
        f" from the baseline alone. Reference setting, one day: healthy f1 {_f1_sd(day)} (modal analysis"
        f" {f1_modal:.4f} Hz), false alarms {_fa(day)}. One-day detection probabilities: {detect}."
        " Days to 90 % by statistic are in the tables.",
        "",
        "**How much of a seasonal f1 change is temperature.** One-day healthy windows, f1 as measured:"
        f" same season as the baseline {_f1_mean_change(same_f, f1_modal)}, summer windows against the"
        f" spring baseline {_f1_mean_change(across_f, f1_modal)} (false alarms {_fa(across_f)}); moved to"
        " 15 °C along the slope fitted on the baseline's passages (weighted least squares of f1 on"
        f" temperature): {_f1_mean_change(same_t, f1_modal)} and {_f1_mean_change(across_t, f1_modal)}"
        f" (false alarms {_fa(across_t)}). Temperature accounts for {explained} of the seasonal change of"
        " the healthy f1 here (the simulator's only seasonal effect is the modulus, f1 ~ sqrt(E(T))), yet"
        f" what the linear compensation leaves, {left}, {verdict}; with a baseline"
        f" spanning both seasons the compensated f1's one-day false alarms are {_fa(span_t)}. The"
        " same-season window sd drops from"
        f" {'n/a' if same_f is None else f'{100 * same_f.sd / same_f.mean:.3f} %'} to"
        f" {'n/a' if same_t is None else f'{100 * same_t.sd / same_t.mean:.3f} %'} with the"
        " compensation: a window's passages are drawn at the baseline period's temperatures (daily"
        " cycle, weather, season), so its mean temperature scatters by their sd over the square root of"
        " its count and its f1 with it, at -0.15 %/°C; the score bins by speed and is compared cell by"
        " cell, the window f1 is one number. Across"
        f" seasons the 10 % part-through crack gives P(1 d) = {part_across['f1']} plain and"
        f" {part_across['f1_T']} compensated"
        + (", meaningless at those false-alarm rates" if fails else "")
        + ". In the reference setting f1's window sd"
        f" ({'n/a' if day is None else f'{100 * day.sd / day.mean:.3f} %'} for a day) is set only by strain"
        " noise and the truck-to-truck scatter of the free vibration, while the smallest crack moves f1"
        " by 0.7 %; on a real bridge temperature (above), humidity and mass changes move f1 by more"
        " than that, and this margin is what they eat. On a real bridge f1 is not linear in temperature (frozen"
        " bearings and asphalt, the Z24's jump below 0 °C), so the slope must be fitted over the"
        " windows' temperatures, as for the score.",
    ]


def discussion(result: StudyResult) -> str:
    """Markdown prose: setting, method, findings (with figures from ``result``), limits."""
    c = result.config
    cutoffs = ["none" if x is None else f"{x:g} Hz" for x in c["cutoffs_hz"]]
    chosen = "none" if c["cutoff_hz"] is None else f"{c['cutoff_hz']:g} Hz"
    ref = "reference"
    best = {cut: _d(result, ref, "score", cut, "part_through_1_10") for cut in cutoffs}
    p1 = {cut: next((r.p_detect for r in rows if r.window_days == 1), math.nan) for cut, rows in best.items()}
    mean1 = {cut: next((r.mean for r in rows if r.window_days == 1), math.nan) for cut, rows in best.items()}
    best_cut = max(mean1, key=lambda k: -math.inf if math.isnan(mean1[k]) else mean1[k]) if mean1 else "n/a"
    di_un = _h(result, ref, "DI", "none", 1)
    di_un7 = _h(result, ref, "DI", "none", 7)
    sc = _h(result, ref, "score", chosen, 1)
    half = _h(result, "reference, half pool", "score", chosen, 1)
    same = "confounded, same season"
    across = "confounded, across seasons"
    span = "confounded, across seasons, baseline spanning both"
    p_part = next(
        (r.p_detect for r in _d(result, ref, "score", chosen, "part_through_1_10") if r.window_days == 1),
        None,
    )
    p_full = next(
        (r.p_detect for r in _d(result, ref, "score", chosen, "full_through_30") if r.window_days == 1), None
    )
    conf1 = _h(result, same, "score", chosen, 1)
    conf1_t = _h(result, same, "score_T", chosen, 1)
    conf1_b = _h(result, same, "score_Tb", chosen, 1)
    across_t = _h(result, across, "score_T", chosen, 1)
    across_b = _h(result, across, "score_Tb", chosen, 1)
    sc_b = _h(result, ref, "score_Tb", chosen, 1)
    p_part_b = next(
        (r.p_detect for r in _d(result, ref, "score_Tb", chosen, "part_through_1_10") if r.window_days == 1),
        None,
    )
    p_full_b = next(
        (r.p_detect for r in _d(result, ref, "score_Tb", chosen, "full_through_30") if r.window_days == 1),
        None,
    )
    f1_day = _h(result, ref, "f1", chosen, 1)
    check = FALSE_ALARM_CHECK
    ref_check, ref_check_b = (_h(result, f"{ref}, {check}", x, chosen, 1) for x in ("score", "score_Tb"))
    same_check, same_check_b = (_h(result, f"{same}, {check}", x, chosen, 1) for x in ("score", "score_Tb"))

    def at_most_one(h: HealthyRow | None) -> str:
        return _met(None if h is None else h.false_alarms_per_year <= 1.0)

    targets = [
        "| target (issue 8) | this run | |",
        "|---|---|---|",
        f"| score detects 10 % part-through in 1 day with P >= 0.9 ({chosen} pre-filter) | P = {_pf(p_part)}"
        f" (per-cell sd: {_pf(p_part_b)}) | {_met(None if p_part is None else p_part >= 0.9)} |",
        f"| score detects 30 % full-through in 1 day with P >= 0.99 | P = {_pf(p_full)}"
        f" (per-cell sd: {_pf(p_full_b)}) | {_met(None if p_full is None else p_full >= 0.99)} |",
        f"| <= 1 false alarm/yr on >= 2,000 healthy 1-day windows (reference) | the false-alarm check's"
        f" windows: {_fa(ref_check)}, 95 % interval {_interval(ref_check)}; per-cell sd {_fa(ref_check_b)},"
        f" {_interval(ref_check_b)}; the tables' windows: {_fa(sc)}, per-cell sd {_fa(sc_b)} |"
        f" {at_most_one(ref_check or sc)}; per-cell sd {at_most_one(ref_check_b or sc_b)} |",
        f"| same, with a +-10 degC daily cycle and 5 % multiple presence | the false-alarm check's windows:"
        f" plain {_fa(same_check)}, 95 % interval {_interval(same_check)}; temperature bins"
        f" {_fa(same_check_b)}, {_interval(same_check_b)}; the tables' windows: plain {_fa(conf1)}, temperature"
        f" bins {_fa(conf1_b)}, compensated {_fa(conf1_t)} | {at_most_one(same_check or conf1)} (plain, the"
        f" service's default); temperature bins {at_most_one(same_check_b or conf1_b)} |",
        f"| calibrated across seasons (one-season baseline) | temperature bins {_fa(across_b)}, 95 % interval"
        f" {_interval(across_b)}; compensated {_fa(across_t)} | {at_most_one(across_b)} (temperature bins) |",
        f"| f1 (issue 12): healthy one-day window sd <= 0.1 % of f1 at {c['trucks_per_day']} trucks/day,"
        f" {100 * c['noise_relative_to_peak']:g} % noise | {_f1_sd(f1_day)} |"
        f" {_met(None if f1_day is None else f1_day.sd <= 0.001 * f1_day.mean)} |",
        f"| default study under 10 minutes on the 2-core machine | {result.elapsed_s:.0f} s"
        + (f" ({'; '.join(result.notes)})" if result.notes else "")
        + f" | {_met(result.elapsed_s < 600)} |",
    ]
    lines = [
        "# Detection under realistic traffic (issue 8)",
        "",
        "`shm-sim study` asks what an operator needs to know beside a DI value: how large is it on a",
        "healthy bridge, how often does a threshold alarm for nothing, and how soon does it see a crack.",
        "It runs the service's own analysis (`app.analysis`: moving-average static estimate, DAF,",
        "velocity bins, equation (10), the calibrated damage score of `app.analysis.damage_score`) on",
        "simulated traffic. Code: `simulator/study/`, `simulator/traffic.py`; the new pure pieces:",
        "`app/analysis/prefilter.py`, `app/analysis/temperature.py`, `app/analysis/presence.py`.",
        "This document is written by `shm-sim study --markdown -o docs/detection.md`; every figure in",
        "the prose below is taken from the run whose tables follow.",
        "",
        "```",
        "shm-sim study                 # default size (pools of "
        f"{c['n_crossings']} crossings per state, {c['healthy_windows']} healthy windows)",
        "shm-sim study --quick         # reduced run, seconds to a minute, rough figures",
        "shm-sim study --json          # figures for scripts",
        "```",
        "",
        "## Targets",
        "",
        *targets,
        "",
        "## Setting",
        "",
        f"- Bridge: the paper's plate (healthy f1 {result.f1_hz['healthy']:.4f} Hz), its 15 gauges, one class A road"
        " (seed 1) under every truck, healthy and damaged (it is one bridge). Cracks: uniform 3 m strip at 8.0 m"
        " (as `shm-sim reproduce`), part-through 1 (the loaded half) and full-through, 10 % and 30 %.",
        f"- Traffic: {c['trucks_per_day']} five-axle trucks a day (the paper truck), payload ±20 % (uniform,"
        " on the semitrailer's payload), speed N(22, 2) m/s clipped to 15-28, lateral position sd 0.2 m about"
        " the lane centre 2.25 m, arrivals from a daily profile (`simulator/traffic.py`).",
        f"- Strain: white noise of {100 * c['noise_relative_to_peak']:g} % of the record's peak, 1 kHz; DAF by"
        " the paper's method with the registered (healthy, 15 °C) f1; velocity bins 0.3 m/s;"
        f" {c['days_baseline']}-day healthy baseline; the score calibrated on the baseline's own passages"
        f" ({c['pseudo_windows']} pseudo-windows).",
        "- Thresholds for at most one false alarm a year with back-to-back windows of L days: the DI's is the",
        "  empirical 1 - L/365.25 quantile of its healthy windows; the score's is norm.isf(L/365.25)",
        "  (2.78 for one day), fixed in advance. 'False alarms/yr' counts healthy windows over it.",
        f"- False-alarm check: {c.get('false_alarm_windows', 0):,} more healthy one-day windows against the same"
        " baseline, for the reference setting and the same-season confounded one (sections 'false-alarm"
        " check'): at one false alarm a year the tables' windows expect 5.5 alarms, too few to tell one"
        " baseline's rate from the target.",
        "",
        "## How the cost is kept to minutes, and why the false-alarm rate is still honest",
        "",
        "2,000 healthy one-day windows are 600,000 passages. The study simulates, per scenario and bridge",
        f"state, a pool of {c['n_crossings']} noise-free crossings (each a fresh draw of speed, payload, lateral",
        f"position, temperature, second truck) and measures each with {c['n_noise']} fresh noise draws. Every",
        "baseline and window draws its passages with replacement from the pool. Conditional on the pool,",
        "baseline and windows are independent draws from one distribution, which is the null hypothesis",
        "the score is calibrated for, so the pool does not bias the false-alarm rate; it replaces the",
        "continuous traffic model by a finite mixture. Measured effect: the reference score's one-day",
        f"false-alarm rate is {_fa(sc)} on the full pool and {_fa(half)} on half of it; a separate check with",
        "pools of 700, 1,400 and 2,800 crossings and 10,000 windows per baseline (`bench/study_score_tail.py",
        "--pools`) found no fall of the rate",
        "with the pool's size (what moves it is the one baseline all windows share, 'Long windows'). Damaged pools reuse",
        "the healthy pool's traffic rows and noise seeds (common random numbers), so damaged and healthy",
        "windows differ by the damage, not by another sample of trucks. The crossings run through one",
        "boundary, `simulator.study.engine.simulate_passages(state, draws)`, with the batched engine of",
        "`simulator/batch.py` (the single-crossing solver's strain within 1e-9 of the peak,",
        "`tests/simulator/test_batch.py`); every record runs on 2 s after the last axle leaves.",
        "",
        "## What the figures say",
        "",
        "**Equation (10) on its own.** Unfiltered, the healthy one-day DI is"
        f" {_ms(di_un)} % and the seven-day DI {_ms(di_un7)} %: a positive floor set by the cell counts"
        " (the issue's 2.96 ± 0.19 and 1.95 ± 0.14 %), so no fixed DI threshold serves every window length,"
        " and the threshold must be measured per bridge and window.",
        "",
        "**The score.** Its healthy one-day distribution is close to N(0, 1), a little below it by design"
        " (the guard, below; tables), so its threshold"
        " follows from the false-alarm rate alone, with no healthy history to measure it on (longer windows:"
        " see 'Long windows' below). The threshold sits in the far tail (a one-day window alarms with"
        " probability 1/365), so how the tail of Q is read matters: correlated gauges make Q a sum of"
        " chi-squares with unequal weights, whose upper tail is heavier than a scaled chi-square with the"
        " same mean and variance, and the score reads Q with its first three cumulants measured on"
        f" {c['pseudo_windows']} pseudo-windows (`app/analysis/damage_score.py`). In separate checks on this"
        " setting (`bench/study_score_tail.py`: reference, 10 Hz, 10,000 one-day windows against each of"
        " 16 baselines from four pools of 700 crossings, seed 1) the three-cumulant reading gave 1.12"
        " false alarms a year for the stated 1 and the two-cumulant one, from the same 2,000"
        " pseudo-windows, 1.79, and single baselines ranged from 0.18 to 2.26 a year, 9 of 16 over the"
        " stated rate: one baseline's rate is not the average over baselines. Each calibration therefore"
        " carries a guard (`tail_guard`): Q is divided by the 95 % bootstrap bound of the factor the"
        " baseline's own sampling error and the cumulants' error can demand, so that with 95 % confidence"
        " one baseline alarms no more often than stated (same checks, guarded: 1 of 16 over, 0.57 a year;"
        " `app/analysis/damage_score.py`, 'The guard'). It moves the healthy one-day mean score to"
        f" {'n/a' if sc is None else f'{sc.mean:.2f}'} (reference, {chosen}). One-day detection of the"
        " 10 % part-through crack, the hardest state, by pre-filter cut-off: "
        + ", ".join(f"{cut}: P = {p:.2f}" for cut, p in p1.items())
        + ".",
        "",
        f"**Pre-filter.** Default: **{chosen}** (`simulator.study.config.DEFAULT_CUTOFF_HZ`), chosen from the"
        " reference figures: the cut-off with the largest mean one-day score of the 10 % part-through crack"
        f" in this run is {best_cut} (mean scores by cut-off: "
        + ", ".join(f"{cut} {m:.2f}" for cut, m in mean1.items())
        + "), at healthy one-day false-alarm rates of "
        + ", ".join(f"{cut} {_fa(_h(result, ref, 'score', cut, 1))}" for cut in cutoffs)
        + ". Why a low-pass helps: 2 % white noise adds its own peak to every DAF (the maximum of many noisy"
        " samples near the strain peak), which raises and scatters the DAF and so hides the crack's change;"
        " a zero-phase low-pass removes most of that noise while the slow response that carries the"
        " crack's signature (the first mode, 4.24 Hz, and the quasi-static shape) passes. The filter is a"
        " per-bridge setting applied identically to baseline and windows (reprocessing after a change is"
        " exact, the raw traces are kept); a cut-off scales with the bridge's f1 (here about 2.4 f1)."
        " `shm-sim reproduce` keeps the paper's unfiltered DAF.",
        "",
        "**Temperature.** The deck's modulus follows E(T) = E_ref (1 - 0.003 (T - 15 °C)), i.e. f1 -0.15 %/°C"
        " (`simulator/traffic.py` gives the sources). With the daily ±10 °C cycle, weather (a random offset"
        " of sd 2 °C per day) and baseline and windows in the same season, the one-day false-alarm rates"
        f" are: plain score {_fa(conf1)}, per-cell temperature regression {_fa(conf1_t)}, temperature bins"
        f" {_fa(conf1_b)}. Across seasons (30-day spring baseline, summer windows about 14 °C warmer on"
        f" average) the plain score alarms at {_fa(_h(result, across, 'score', chosen, 1))} and the per-cell"
        f" regression at {_fa(across_t)}. The regression (`app/analysis/temperature.py`) extrapolates a line"
        " fitted over the baseline's temperatures, and the DAF is not linear in temperature over ~15 °C:"
        " temperature moves f1 and so slides the DAF-velocity pattern along the speed axis, and a 15 °C"
        " shift (-2.3 % in f1) changes the DAFs by more than the 10 % part-through crack does (-0.7 % in"
        " f1). Undoing the slide by binning on the speed parameter v·f1_ref/f1(T) does not work either:"
        " `bench/study_speed_parameter.py` shows the same trucks at the same speed parameter 10 °C warmer"
        " or colder change the gauges' DAFs by about as much as the 10 % part-through crack does"
        " (noise-free, 60 trucks: mean change per gauge 1.5-1.6e-3 against 1.0e-3 for the crack, rms"
        " 2.3e-3 against 2.1e-3), since the trucks' suspension and tyre frequencies, and the static"
        " estimate's span, do not follow the deck's f1.",
        "",
        "**Temperature bins: compare like with like.** The temperature-binned score (`score, temperature"
        " bins, per-cell sd` in the tables) splits every (sensor, velocity bin) cell into"
        f" {c['temperature_bin_width_c']:g} °C bins of the passage's deck temperature and compares a window"
        " with its baseline only in the cells both hold; a window's passages at temperatures the baseline"
        " never saw fall in no compared cell and are not assessed. Two things make it hold its"
        " false-alarm rate: within a bin the temperature effect is a small fraction of a cell's scatter,"
        " and each cell is standardised by its own baseline sd, read through Student's t on n_b - 1"
        " degrees of freedom and mapped to the normal z of the same tail probability"
        " (`app.analysis.damage_score`, `per_cell_sd`), not by the sensor's sd pooled over all cells. A"
        " pooled sd misstates the scatter of the cells a window falls in when these are not the"
        " baseline's typical ones (a summer window falls in the spring baseline's warmest bins), and over"
        " the ~1,000 cells of a day a small error in every z adds up: across seasons the same bins"
        f" with the pooled sd give {_ms(_h(result, across, 'score_Tp', chosen, 1))} and {_fa(_h(result, across, 'score_Tp', chosen, 1))},"
        f" with each cell's own {_ms(across_b)}. Across seasons the temperature-binned score gives"
        f" {_fa(across_b)} (95 % interval {_interval(across_b)}), and"
        f" {_fa(_h(result, span, 'score_Tb', chosen, 1))} with a baseline spanning both seasons; the 10 %"
        " part-through crack in summer windows against the spring baseline is detected in one day with"
        f" P = {_p(_d(result, across, 'score_Tb', chosen, 'part_through_1_10'), 1)}"
        f" (mean score {_mean1(_d(result, across, 'score_Tb', chosen, 'part_through_1_10'))}). Its price:"
        " only the temperatures the baseline saw are assessed, so a window far outside them is assessed on"
        " few cells or none (no score: not assessable, rather than an alarm). With every two-truck"
        " passage kept it alarms at"
        f" {_fa(_h(result, 'confounded, same season, unflagged, nothing left out', 'score_Tb', chosen, 1))}"
        " (the plain score at"
        f" {_fa(_h(result, 'confounded, same season, unflagged, nothing left out', 'score', chosen, 1))}). In"
        " the reference setting, one temperature, it is the per-cell-sd score: one-day false alarms"
        f" {_fa(sc_b)}, mean one-day score of the 10 % part-through crack"
        f" {_mean1(_d(result, ref, 'score_Tb', chosen, 'part_through_1_10'))} against"
        f" {_mean1(_d(result, ref, 'score', chosen, 'part_through_1_10'))} with the pooled sd (each cell"
        " weighed by its own scatter). Each cell's own sd has its own sampling error, shared by every"
        " window compared with that baseline, and the guard covers it only through the cumulants (its"
        " resampling of the baseline models the pooled sd), so one baseline's false-alarm rate is"
        " less well held with it than with the pooled sd (false-alarm check, same season:"
        f" {_fa(same_check_b)} against {_fa(same_check)}; reference: {_fa(ref_check_b)} against"
        f" {_fa(ref_check)}); the known remedies, not tried here, are to shrink a small cell's variance"
        " toward its sensor's (a moderated t, Smyth 2004) and to resample the baseline for the per-cell"
        " sd too."
        + (
            " **So across seasons the temperature-binned score holds the target in this run; the plain"
            " and regression scores do not.**"
            if across_b is not None and across_b.false_alarms_per_year <= 1.0
            else " **Across seasons the target is not met in this run, not even with temperature bins.**"
        ),
        "",
        "**How the confounded pool is built, and why.** Each of"
        f" {c['confounded_vehicles']} single-truck and {c['confounded_two_truck_vehicles']} two-truck vehicles"
        f" is simulated at every temperature of a {c['temperature_grid_step_c']:g} °C grid covering both"
        " periods, and between two grid temperatures a vehicle's DAF (each noise draw's) is interpolated"
        " linearly (assumed: linear over one step), so passages come at any temperature. A passage at"
        " temperature T takes a vehicle drawn independently of T. An earlier version of this study drew"
        " each crossing's temperature with its truck, so the few crossings near a temperature were the"
        " only trucks ever seen there: a window and a baseline compared at one temperature saw the same"
        " handful of trucks, and at two nearby temperatures different handfuls, a difference in traffic,"
        " not in the bridge, that every window shared. A statistic that compares like temperatures, as"
        " the temperature-binned score does, cannot be judged on such a pool; with the grid, a vehicle's"
        " identity carries no temperature.",
        "",
        *_f1_paragraphs(result, chosen),
        "",
        "**Multiple presence.** Flagged passages (B-WIM systems report a second vehicle) are left out by"
        " default. The record check of `app/analysis/presence.py` (record longer than the vehicle's own"
        " crossing, or a loaded span at the record's ends) catches the shares in the last table; a truck in"
        " the other lane that enters after and leaves before the first is invisible to it (same length, zero"
        " ends). Same-season one-day false alarms of the plain score: vendor flags"
        f" {_fa(_h(result, same, 'score', chosen, 1))}; no flags but the record check"
        f" {_fa(_h(result, 'confounded, same season, unflagged, record check', 'score', chosen, 1))}; nothing"
        f" left out {_fa(_h(result, 'confounded, same season, unflagged, nothing left out', 'score', chosen, 1))}.",
        "",
        "## Where it works, where it does not, what a real bridge adds",
        "",
        "- Works: one vehicle class at a constant temperature: the score's healthy distribution is N(0, 1)"
        " to within the measurement and the guard's shift (one-day false alarms"
        f" {_fa(ref_check)}, interval {_interval(ref_check)}, on the false-alarm check's windows against"
        f" the same baseline; {_fa(sc)} on the tables') and it sees the 10 % part-through crack within a day with"
        " the pre-filter (tables). Days to 90 % detection of 10 % part-through, score,"
        f" {chosen}: {days_to_detection(_d(result, ref, 'score', chosen, 'part_through_1_10'))}.",
        "- Long windows (reference, "
        + ", ".join(
            f"{d} d: {_fa(_h(result, ref, 'score', chosen, d))}" for d in result.config["window_days"]
        )
        + "): every window is compared with one and the same baseline, whose own sampling error is a fixed"
        " offset in every cell, and the calibration's pseudo-windows, drawn from that baseline, average"
        " over baselines rather than condition on this one. The offset's share of a cell's variance is"
        " n_w / (n_w + n_b): 3 % for a day against 30 days, 19 % for a week, so without the guard the rate"
        " grew with the window length (docs/detection.md at commit 1a7f86f: 1.28/yr for a day, 2.09/yr for a"
        " week). The guard's bootstrap of the baseline measures that offset for the window length it is"
        " calibrated for; a baseline several times longer than the window shrinks it.",
        "- Does not: the plain or regression score with a baseline from another season (temperature"
        " effects larger than the crack); with temperature bins, windows at temperatures the baseline never"
        " saw, which are not assessed; unflagged side-by-side trucks; any change of the traffic mix inside a"
        " class (a new fleet of trailers, a speed limit) looks like damage to a statistic this sensitive, by"
        " construction.",
        "- A real bridge adds what the simulator leaves out: temperature gradients and frozen bearings or"
        " asphalt (the Z24 stiffened sharply below 0 °C), a road surface that wears, WIM speed and axle errors"
        " (bins move), gauges that drift, coloured (not white) noise, vehicles outside the model's linear"
        " tyre range, and traffic whose distribution drifts. Each of these needs the same treatment as"
        " temperature here: either the baseline covers it or a model removes it, and the healthy false-alarm"
        " rate must be measured on the bridge's own data before an alarm is trusted.",
        "",
        "Approximations of the study: two trucks' interactions with the deck are computed separately and"
        " superposed (linear bridge); modal damping ratios are kept constant over temperature; the pool"
        " replaces the traffic population by a finite sample (effect measured above); 5-axle trucks only"
        " (mixed classes exist in `simulator/traffic.py` but the DI and score use the baseline's class).",
    ]
    return "\n".join(lines) + "\n"
