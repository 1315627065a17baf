"""``shm-sim``: the simulator's command line.

::

    shm-sim modes    [--scenario F] [--n-modes N] [--damage-extent E --damage-loss L ...] [--json]
    shm-sim crossing [--scenario F] [--speed-m-s V] [--output P.json] [--truth T.json] [--json]
    shm-sim sweep    [--scenario F] --speed-min A --speed-max B --speed-step S [--format csv|json] [--output P]
    shm-sim feed     --url URL (--bridge-id N | --register) [--count K] [--rate R] [--speed-min A --speed-max B]
    shm-sim reproduce [--tables 2,3,...] [--speed-step-m-s S] [--n-modes N] [--json | --markdown] [--output P]

A scenario is a JSON file (see :mod:`simulator.scenario`); a bare name such as
``paper_healthy_20ms`` is looked up in ``simulator/scenarios``. Without
``--scenario`` the paper's plate, truck and gauges are used on a smooth road.
Machine-readable output goes to stdout (``--json``); progress and messages go to
stderr.

This module parses the arguments and dispatches; the commands' work lives beside the code
it drives: :mod:`simulator.sweep`, :mod:`simulator.feed` (the HTTP client),
:mod:`simulator.reproduce` and :mod:`simulator.registration` (what the service registers).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from simulator import feed, output, reproduce, sweep, vbi
from simulator import scenario as scen
from simulator.progress import ProgressBar, warn_lift_off
from simulator.registration import healthy_f1_hz
from simulator.reproduce import ALL_TABLES, NOISE_DRAWS, ReproductionConfig


# --------------------------------------------------------------------------- helpers
def _load(args: argparse.Namespace) -> scen.Scenario:
    base = scen.load_scenario(args.scenario) if args.scenario else scen.Scenario()
    overrides: dict[str, Any] = {}
    for name in ("speed_m_s", "n_modes", "dt_s", "solver", "lead_s", "tail_s"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    scenario = base.with_overrides(**overrides) if overrides else base
    codes = getattr(args, "sensors", None)
    if codes:
        scenario = scenario.with_sensors([c.strip() for c in codes.split(",") if c.strip()])
    return scenario


def _emit(text: str, path: str | None) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")


def _parse_time(text: str) -> datetime:
    """ISO 8601 (``Z`` allowed); a time without a zone is UTC."""
    moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
    return moment if moment.tzinfo else moment.replace(tzinfo=UTC)


def _add_scenario_options(parser: argparse.ArgumentParser, speed: bool = True) -> None:
    parser.add_argument(
        "--scenario",
        help="scenario JSON file or the name of a bundled one "
        "(default: paper plate, paper truck, smooth road, 20 m/s)",
    )
    parser.add_argument(
        "--n-modes", type=int, dest="n_modes", help="bridge modes kept (overrides the scenario)"
    )
    parser.add_argument("--dt-s", type=float, dest="dt_s", help="time step, s (overrides the scenario)")
    parser.add_argument(
        "--solver", choices=("modal", "direct"), help="bridge solver (overrides the scenario)"
    )
    if speed:
        parser.add_argument("--speed-m-s", type=float, dest="speed_m_s", help="vehicle speed, m/s")
    parser.add_argument(
        "--sensors",
        metavar="CODES",
        help="keep only these gauges, comma-separated, e.g. A3,B3,C3 (the README's 3-sensor bridge; "
        "default: every gauge of the scenario, the paper's 15 A1-C5)",
    )


def _speeds(args: argparse.Namespace) -> NDArray[np.float64]:
    if args.speeds:
        return np.array([float(v) for v in args.speeds.split(",")])
    if args.speed_step <= 0 or args.speed_max < args.speed_min:
        raise SystemExit("shm-sim: need --speed-min <= --speed-max and --speed-step > 0")
    n = int(np.floor((args.speed_max - args.speed_min) / args.speed_step + 1e-9)) + 1
    return args.speed_min + args.speed_step * np.arange(n)


# --------------------------------------------------------------------------- modes
def cmd_modes(args: argparse.Namespace) -> int:
    scenario = _load(args)
    if args.damage_extent:
        damage = scen.DamageSpec(
            extent=args.damage_extent,
            loss_fraction=args.damage_loss,
            centre_x_m=args.damage_centre_x_m,
            shape=args.damage_shape,
        )
        scenario = scenario.model_copy(update={"damage": damage})
    n_modes = args.n_modes or 6
    bridge = scen.build_bridge(scenario.bridge, scenario.damage)
    basis = bridge.modes(n_modes)
    document: dict[str, Any] = {
        "bridge": scenario.bridge.type,
        "damage": scenario.damage.model_dump() if scenario.damage else None,
        "n_dof": int(bridge.n_dof),
        "frequencies_hz": [float(f) for f in basis.frequencies_hz],
        "damping_ratios": [float(z) for z in basis.damping_ratios],
    }
    if scenario.damage is not None:
        healthy = scen.build_bridge(scenario.bridge, None).modes(n_modes).frequencies_hz
        document["healthy_frequencies_hz"] = [float(f) for f in healthy]
        document["relative_change_percent"] = [float(v) for v in 100 * (basis.frequencies_hz / healthy - 1)]
    if args.json:
        _emit(json.dumps(document, indent=2), None)
        return 0
    print(
        f"{scenario.bridge.type}, {bridge.n_dof} DOF"
        + (f", damage {scenario.damage.model_dump()}" if scenario.damage else "")
    )
    print(" mode  frequency_hz  damping_ratio" + ("  change_%" if scenario.damage else ""))
    for i, (f, z) in enumerate(zip(basis.frequencies_hz, basis.damping_ratios)):
        extra = f"  {document['relative_change_percent'][i]:+8.2f}" if scenario.damage else ""
        print(f" {i + 1:4d}  {f:12.4f}  {z:13.4f}{extra}")
    return 0


# --------------------------------------------------------------------------- crossing
def cmd_crossing(args: argparse.Namespace) -> int:
    scenario = _load(args)
    built = scen.build(scenario)
    started = time.perf_counter()
    result = built.run()
    elapsed = time.perf_counter() - started
    warn_lift_off(result)
    noise = output.MeasurementNoise(**scenario.noise.model_dump())
    measured_at = _parse_time(args.measured_at) if args.measured_at else None
    passage = output.passage_document(
        result,
        built.vehicle,
        passage_id=args.passage_id,
        measured_at=measured_at,
        noise=noise,
        downsample=scenario.downsample,
        temperature_c=args.temperature_c,
        lane=args.lane,
    )
    if args.output:
        output.write_json(passage, args.output)
    summary: dict[str, Any] = {
        "passage_id": passage["passage_id"],
        "speed_m_s": result.speed_m_s,
        "n_samples": int(result.time_s[:: scenario.downsample].size),
        "sampling_rate_hz": passage["sampling_rate_hz"],
        "iterations": result.iterations,
        "elapsed_s": round(elapsed, 4),
        "peak_strain_microstrain": {
            c: float(v) for c, v in zip(result.sensor_codes, result.strain_microstrain.max(axis=1))
        },
        "output": args.output,
    }
    if args.truth:
        truth = vbi.exact_static_response(built.solver, result)
        output.write_json(
            output.truth_document(result, truth, passage["passage_id"], scenario.downsample), args.truth
        )
        summary["daf_exact"] = {c: float(v) for c, v in zip(result.sensor_codes, truth.daf)}
        summary["truth"] = args.truth
    if not args.output and not args.json:
        _emit(json.dumps(passage, separators=(",", ":")), None)  # the passage itself on stdout
        return 0
    if args.json:
        _emit(json.dumps(summary, indent=2), None)
    else:
        print(
            f"passage {summary['passage_id']}: {summary['n_samples']} samples at {summary['sampling_rate_hz']:g} Hz, "
            f"{result.iterations} iterations, {elapsed * 1000:.1f} ms -> {args.output}"
        )
        if args.truth:
            print("exact DAF: " + ", ".join(f"{c} {v:.3f}" for c, v in summary["daf_exact"].items()))
    return 0


# --------------------------------------------------------------------------- sweep
def cmd_sweep(args: argparse.Namespace) -> int:
    built = scen.build(_load(args))
    speeds = _speeds(args)
    bar = ProgressBar(len(speeds), enabled=not args.quiet)
    filter_f1_hz = args.f1_hz if args.f1_hz is not None else healthy_f1_hz(built)
    rows = sweep.sweep_rows(built, speeds, bar, f1_hz=filter_f1_hz)
    fmt = "json" if args.json else args.format
    text = sweep.sweep_json(built, rows, filter_f1_hz) if fmt == "json" else sweep.sweep_csv(rows)
    _emit(text, args.output)
    return 0


# --------------------------------------------------------------------------- feed
def cmd_feed(args: argparse.Namespace) -> int:
    built = scen.build(_load(args))
    options = feed.FeedOptions(
        url=args.url,
        bridge_id=args.bridge_id,
        register=args.register,
        name=args.name,
        window_s=args.window_s,
        velocity_bin_m_s=args.velocity_bin_m_s,
        count=args.count,
        rate_per_s=args.rate,
        speed_min_m_s=args.speed_min,
        speed_max_m_s=args.speed_max,
        seed=args.seed,
        id_prefix=args.id_prefix,
        start_at=_parse_time(args.start_at) if args.start_at else None,
        interval_s=args.interval_s,
        temperature_c=args.temperature_c,
        lane=args.lane,
        retries=args.retries,
        backoff_s=args.backoff_s,
        timeout_s=args.timeout_s,
        json_output=args.json,
        progress=not args.quiet,
        api_key=Path(args.api_key_file).read_text().strip() if args.api_key_file else None,
        baseline_after=args.baseline_after,
        baseline_wait_s=args.baseline_wait_s,
        heartbeat_file=args.heartbeat_file,
        stop_after_refusals=args.stop_after_refusals,
    )
    return feed.run_feed(built, options)


# --------------------------------------------------------------------------- reproduce
def _table_list(text: str) -> tuple[int, ...]:
    try:
        tables = tuple(sorted({int(v) for v in text.split(",") if v.strip()}))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--tables takes numbers 2-7 separated by commas, got {text!r}"
        ) from None
    if not tables or not set(tables) <= set(ALL_TABLES):
        raise argparse.ArgumentTypeError(f"--tables takes numbers 2-7, got {text!r}")
    return tables


def cmd_reproduce(args: argparse.Namespace) -> int:
    try:
        config = ReproductionConfig(
            tables=args.tables,
            speed_step_m_s=args.speed_step_m_s,
            speed_min_kmh=args.speed_min_kmh,
            speed_max_kmh=args.speed_max_kmh,
            n_modes=args.n_modes,
            road_seed=args.road_seed,
            noise_seed=args.noise_seed,
            noise_draws=args.noise_draws,
            min_dynamic_increment=args.min_dynamic_increment,
        )
    except ValueError as error:
        print(f"shm-sim: {error}", file=sys.stderr)
        return 2
    result = reproduce.reproduce(config, progress=not args.quiet)
    if result.n_lift_off:
        print(
            f"shm-sim: warning: {result.n_lift_off} crossings had a negative wheel force (linear tyres)",
            file=sys.stderr,
        )
    if args.json:
        _emit(json.dumps(reproduce.result_document(result), indent=1), args.output)
    elif args.markdown:
        _emit(reproduce.format_markdown(result), args.output)
    else:
        _emit(reproduce.format_result(result), args.output)
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from simulator import study

    base = study.StudyConfig.quick() if args.quick else study.StudyConfig()
    changes = {
        "days_baseline": args.days_baseline,
        "trucks_per_day": args.trucks_per_day,
        "healthy_windows": args.healthy_windows,
        "damaged_windows": args.damaged_windows,
        "n_crossings": args.n_crossings,
        "seed": args.seed,
        "workers": args.workers,
    }
    config = study.replace_config(base, {k: v for k, v in changes.items() if v is not None})
    result = study.run_study(config, progress_enabled=not args.quiet)
    if args.json:
        _emit(json.dumps(study.result_document(result), indent=1), args.output)
    elif args.markdown:
        _emit(study.format_markdown(result, study.discussion(result)), args.output)
    else:
        _emit(study.format_result(result), args.output)
    return 0


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shm-sim",
        description="Vehicle-bridge interaction simulator "
        "(paper plate, 5-axle truck, ISO 8608 roads) producing WIM passages.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "modes",
        help="natural frequencies of the bridge, optionally damaged",
        description="Natural frequencies and damping ratios of the scenario's bridge.",
    )
    _add_scenario_options(p, speed=False)
    p.add_argument(
        "--damage-extent",
        choices=("full_through", "part_through_1", "part_through_2"),
        help="add a crack over a 3 m strip with this transverse extent",
    )
    p.add_argument("--damage-loss", type=float, default=0.3, help="stiffness loss fraction (default 0.3)")
    p.add_argument(
        "--damage-centre-x-m", type=float, default=8.0, help="strip centre from the entry support, m"
    )
    p.add_argument(
        "--damage-shape", choices=("uniform", "triangular"), default="uniform", help="loss profile"
    )
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser(
        "crossing",
        help="simulate one passage and write it as ingestion JSON",
        description="One crossing -> one passage in the service's ingestion JSON.",
    )
    _add_scenario_options(p)
    p.add_argument(
        "--lead-s",
        type=float,
        dest="lead_s",
        help="record before the first axle enters, s (overrides the scenario; default 0)",
    )
    p.add_argument(
        "--tail-s",
        type=float,
        dest="tail_s",
        help="record after the last axle leaves (free vibration), s (overrides the scenario; default 0)",
    )
    p.add_argument("--output", "-o", help="passage file (default: the passage on stdout)")
    p.add_argument("--truth", help="also write the truth file (exact static strain, deflection, exact DAF)")
    p.add_argument("--passage-id", help="passage id (default: derived from the content)")
    p.add_argument("--measured-at", help="ISO 8601 time of the passage (default: now)")
    p.add_argument("--temperature-c", type=float, help="temperature to report, C")
    p.add_argument("--lane", type=int, help="lane number to report")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=cmd_crossing)

    p = sub.add_parser(
        "sweep",
        help="DAF per gauge over a range of speeds (CSV or JSON)",
        description="Crossings over a range of speeds -> exact and MAF-estimated DAF per gauge.",
    )
    _add_scenario_options(p, speed=False)
    p.add_argument("--speed-min", type=float, default=10.0, help="first speed, m/s")
    p.add_argument("--speed-max", type=float, default=30.0, help="last speed, m/s")
    p.add_argument("--speed-step", type=float, default=1.0, help="speed step, m/s")
    p.add_argument("--speeds", help="comma-separated speeds, m/s (instead of min/max/step)")
    p.add_argument(
        "--lead-s",
        type=float,
        dest="lead_s",
        help="record before the first axle enters, s (overrides the scenario; default 0)",
    )
    p.add_argument(
        "--tail-s",
        type=float,
        dest="tail_s",
        help="record after the last axle leaves (free vibration), s (overrides the scenario; default 0)",
    )
    p.add_argument(
        "--f1-hz",
        type=float,
        default=None,
        help="first frequency for the MAF filter span (default: the healthy bridge's)",
    )
    p.add_argument("--format", choices=("csv", "json"), default="csv", help="output format")
    p.add_argument("--output", "-o", help="output file (default stdout)")
    p.add_argument("--json", action="store_true", help="same as --format json")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "feed",
        help="post simulated passages to a running service",
        description="Post simulated passages (seeded random speeds) to POST /v1/bridges/{id}/passages, "
        "retrying network errors, 429 and 5xx with the same passage_id; stops after repeated identical "
        "refusals (--stop-after-refusals). The last line on stdout is a JSON summary: sent, accepted, "
        "replayed, refused (by status), elapsed_s, stopped_reason.",
    )
    _add_scenario_options(p, speed=False)
    p.add_argument("--url", default=feed.FeedOptions.url, help="service base URL")
    p.add_argument("--bridge-id", type=int, help="target bridge id")
    p.add_argument(
        "--register", action="store_true", help="register the scenario's bridge first and use its id"
    )
    p.add_argument("--name", default=feed.FeedOptions.name, help="bridge name for --register")
    p.add_argument(
        "--window-s", type=int, default=feed.FeedOptions.window_s, help="DI window for --register, s"
    )
    p.add_argument(
        "--velocity-bin-m-s",
        type=float,
        default=feed.FeedOptions.velocity_bin_m_s,
        help="velocity bin for --register, m/s",
    )
    p.add_argument("--count", type=int, default=feed.FeedOptions.count, help="passages to send")
    p.add_argument(
        "--rate",
        type=float,
        default=feed.FeedOptions.rate_per_s,
        help="passages per second (0: as fast as possible)",
    )
    p.add_argument(
        "--speed-min", type=float, default=feed.FeedOptions.speed_min_m_s, help="lowest speed, m/s"
    )
    p.add_argument(
        "--speed-max", type=float, default=feed.FeedOptions.speed_max_m_s, help="highest speed, m/s"
    )
    p.add_argument("--seed", type=int, default=feed.FeedOptions.seed, help="seed of the speeds (and noise)")
    p.add_argument("--id-prefix", help="passage id prefix (default sim-<seed>-<start time>)")
    p.add_argument(
        "--start-at", help="ISO 8601 time of the first passage (default: each passage is stamped now)"
    )
    p.add_argument(
        "--interval-s",
        type=float,
        default=feed.FeedOptions.interval_s,
        help="time between passages with --start-at, s",
    )
    p.add_argument("--temperature-c", type=float, help="temperature to report, C")
    p.add_argument("--lane", type=int, help="lane number to report")
    p.add_argument(
        "--retries",
        type=int,
        default=feed.FeedOptions.retries,
        help="retries per request on network errors, 429, 5xx",
    )
    p.add_argument(
        "--backoff-s",
        type=float,
        default=feed.FeedOptions.backoff_s,
        help="first retry delay, doubled each time",
    )
    p.add_argument("--timeout-s", type=float, default=feed.FeedOptions.timeout_s, help="HTTP timeout, s")
    p.add_argument(
        "--api-key-file", metavar="PATH", help="file holding the API key, sent as Authorization: Bearer"
    )
    p.add_argument(
        "--baseline-after",
        type=int,
        default=feed.FeedOptions.baseline_after,
        metavar="N",
        help="build and activate a baseline over the first N passages, then go on (0: never)",
    )
    p.add_argument(
        "--baseline-wait-s",
        type=float,
        default=feed.FeedOptions.baseline_wait_s,
        help="how long to retry the baseline while its passages are still queued, s",
    )
    p.add_argument(
        "--heartbeat-file", metavar="PATH", help="touch this file after each passage (a health check)"
    )
    p.add_argument(
        "--stop-after-refusals",
        type=int,
        default=feed.FeedOptions.stop_after_refusals,
        metavar="N",
        help="stop after N consecutive passages refused (4xx) with the same status and problem type, "
        f"with one line saying what the server answered (default {feed.DEFAULT_STOP_AFTER_REFUSALS}; 0: never)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="progress messages (registration, baseline) as JSON lines too; "
        "the final summary is always one JSON line on stdout",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_feed)

    p = sub.add_parser(
        "reproduce",
        help="the paper's Tables 2-7 from our models, beside the paper's",
        description="Recompute the paper's Table 2 (f1) and Tables 3-7 (DI per section) with "
        "this simulator and print them beside the published values "
        "(see simulator/reproduce/ and docs/reproduction.md).",
    )
    p.add_argument(
        "--tables",
        type=_table_list,
        default=ReproductionConfig.tables,
        help="comma-separated paper tables to compute (default 2,3,4,5,6,7)",
    )
    p.add_argument(
        "--speed-step-m-s",
        type=float,
        default=ReproductionConfig.speed_step_m_s,
        help="speed step and bin width, m/s (paper: 0.3)",
    )
    p.add_argument(
        "--speed-min-kmh",
        type=float,
        default=ReproductionConfig.speed_min_kmh,
        help="lowest speed, km/h (paper: 10)",
    )
    p.add_argument(
        "--speed-max-kmh",
        type=float,
        default=ReproductionConfig.speed_max_kmh,
        help="highest speed, km/h (paper: 120)",
    )
    p.add_argument(
        "--n-modes",
        type=int,
        default=ReproductionConfig.n_modes,
        help="bridge modes of the modal solver (default 10)",
    )
    p.add_argument(
        "--road-seed",
        type=int,
        default=ReproductionConfig.road_seed,
        help="seed of the class A and B roads (default 1)",
    )
    p.add_argument(
        "--noise-seed",
        type=int,
        default=ReproductionConfig.noise_seed,
        help="seed of the DAF noise of Tables 5-6 (default 0)",
    )
    p.add_argument(
        "--noise-draws",
        choices=NOISE_DRAWS,
        default=ReproductionConfig.noise_draws,
        help="each state its own noise draws (default), or the same draws for every state",
    )
    p.add_argument(
        "--min-dynamic-increment",
        type=float,
        default=ReproductionConfig.min_dynamic_increment,
        help="leave out bins whose healthy |DAF - 1| is below this (service default 0.01; 0: none)",
    )
    p.add_argument("--output", "-o", help="output file (default stdout)")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument("--markdown", action="store_true", help="Markdown tables (as in docs/reproduction.md)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser(
        "study",
        help="false alarms and detection of the DI and the score under realistic traffic",
        description="Healthy baseline and healthy and damaged windows of realistic traffic "
        "(payload, speed, lateral position, 2 %% strain noise, class A road, temperature, multiple "
        "presence), analysed with the service's own code: DI and damage score per window length "
        "(see simulator/study/ and docs/detection.md).",
    )
    p.add_argument("--days-baseline", type=int, help="healthy baseline, days (default 30)")
    p.add_argument("--trucks-per-day", type=int, help="5-axle trucks per day (default 300)")
    p.add_argument("--healthy-windows", type=int, help="healthy windows per window length (default 2000)")
    p.add_argument("--damaged-windows", type=int, help="damaged windows per state and length (default 200)")
    p.add_argument("--n-crossings", type=int, help="crossings simulated per scenario and state")
    p.add_argument("--workers", type=int, help="processes simulating crossings (default 2)")
    p.add_argument("--seed", type=int, help="seed of every draw (default 0)")
    p.add_argument("--quick", action="store_true", help="a reduced run (seconds; rough figures)")
    p.add_argument("--output", "-o", help="output file (default stdout)")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument("--markdown", action="store_true", help="the Markdown document docs/detection.md")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``shm-sim``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except scen.ScenarioError as error:
        print(f"shm-sim: {error}", file=sys.stderr)
        return 2
    except vbi.ConvergenceError as error:
        print(f"shm-sim: {error}", file=sys.stderr)
        return 3
    except (ValidationError, ValueError) as error:
        # A bad option value (speed 0, loss 1.5, ...): one line that names it, no traceback.
        message = str(error).splitlines()
        print(f"shm-sim: invalid input: {' '.join(line.strip() for line in message[:3])}", file=sys.stderr)
        return 2
    except Exception as error:
        if not feed.is_network_error(error):
            raise
        print(f"shm-sim: cannot reach the service ({type(error).__name__}: {error})", file=sys.stderr)
        return 4


if __name__ == "__main__":
    sys.exit(main())
