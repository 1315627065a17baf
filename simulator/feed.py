"""``shm-sim feed``: post simulated passages to a running service, as a WIM vendor would.

The client registers the scenario's bridge (optionally), then sends ``count`` crossings at
seeded random speeds to ``POST /v1/bridges/{id}/passages``. A network error, a 429 or a 5xx is
retried with the SAME body, hence the same ``passage_id``, which the service recognises as a
repeat (HTTP 200) rather than a second passage. With ``start_at`` the bodies are a pure function
of the options, so a re-run with the same ``id_prefix`` sends identical passages.

With ``api_key`` every request carries ``Authorization: Bearer <key>``. With
``baseline_after`` N, once N passages are sent the feed builds and activates a baseline over
their measurement period (``POST /v1/bridges/{id}/baselines``), retrying while the service
answers 409 because some of them are still queued, then goes on sending: the passages after
it get DI values. With ``heartbeat_file`` the file is touched after each passage and each
wait (``shm check-heartbeat`` is the container's health check).

A refusal (a 4xx answer) is the service saying the passage is wrong, and the next one, built
the same way, will be refused the same way: after ``stop_after_refusals`` (default
:data:`DEFAULT_STOP_AFTER_REFUSALS`) consecutive passages refused with the same status and
problem ``type``, the feed stops with one line on stderr saying what the server answered,
instead of sending the rest. Each run of identical refusals is reported once, not per passage.
The last line on stdout is always the summary, one JSON object (:func:`summary_document`).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from simulator import output
from simulator import scenario as scen
from simulator.progress import ProgressBar
from simulator.registration import bridge_registration

if TYPE_CHECKING:
    import httpx

__all__ = [
    "DEFAULT_STOP_AFTER_REFUSALS",
    "FeedOptions",
    "RefusalRun",
    "build_baseline",
    "is_network_error",
    "post_with_retry",
    "run_feed",
]

#: Consecutive passages refused with the same status and problem type before the feed stops.
#: Five: one or two may be a transient conflict (a 409 of a replayed id); five in a row of the
#: same kind is a feed that does not fit the bridge (unknown sensors, a clock in the future).
DEFAULT_STOP_AFTER_REFUSALS = 5


@dataclass(frozen=True)
class FeedOptions:
    """What ``shm-sim feed`` sends, where, and how it retries (the command's options).

    Attributes
    ----------
    url : str
        Service base URL.
    bridge_id : int or None
        Target bridge; None with ``register``.
    register : bool
        Register the scenario's bridge first (``name``, ``window_s``, ``velocity_bin_m_s``).
    count : int
        Passages to send.
    rate_per_s : float
        Passages per second; 0 sends as fast as possible.
    speed_min_m_s, speed_max_m_s : float
        Range of the uniformly drawn speeds, m/s.
    seed : int
        Seed of the speeds (and, offset, of the measurement noise).
    id_prefix : str or None
        Passage id prefix (default ``sim-<seed>-<start time>``).
    start_at : datetime or None
        Time of the first passage; the next ones ``interval_s`` apart. None stamps each passage now.
    temperature_c : float or None
        Temperature to report, C.
    lane : int or None
        Lane to report.
    retries : int
        Retries per request on network errors, 429 and 5xx.
    backoff_s : float
        First retry delay, s, doubled each time.
    timeout_s : float
        HTTP timeout, s.
    json_output : bool
        JSON lines on stdout instead of text.
    progress : bool
        Draw a progress bar on stderr.
    api_key : str or None
        Sent as ``Authorization: Bearer <key>``.
    baseline_after : int
        Build and activate a baseline once this many passages are sent; 0: never.
    baseline_wait_s : float
        How long to keep retrying the baseline while passages are still queued, s.
    heartbeat_file : str or None
        Touched after each passage and each wait.
    stop_after_refusals : int
        Stop after this many consecutive passages refused (4xx) with the same status and
        problem ``type``; 0: never stop, send all ``count``.
    """

    url: str = "http://127.0.0.1:8000"
    bridge_id: int | None = None
    register: bool = False
    name: str = "paper-bridge"
    window_s: int = 86_400
    velocity_bin_m_s: float = 0.3
    count: int = 10
    rate_per_s: float = 1.0
    speed_min_m_s: float = 15.0
    speed_max_m_s: float = 25.0
    seed: int = 0
    id_prefix: str | None = None
    start_at: datetime | None = None
    interval_s: float = 60.0
    temperature_c: float | None = None
    lane: int | None = None
    retries: int = 5
    backoff_s: float = 0.5
    timeout_s: float = 10.0
    json_output: bool = False
    progress: bool = True
    api_key: str | None = None
    baseline_after: int = 0
    baseline_wait_s: float = 600.0
    heartbeat_file: str | None = None
    stop_after_refusals: int = DEFAULT_STOP_AFTER_REFUSALS


def _problem(response: httpx.Response) -> dict[str, Any]:
    """The answer's problem document (RFC 9457), or {} when it is not one."""
    return _json_or_empty(response)


def describe_answer(response: httpx.Response) -> str:
    """One line for an answer: status, problem type, title, detail and the first field error."""
    problem = _problem(response)
    if not problem:
        return f"HTTP {response.status_code} {response.text[:200]!r}"
    parts = [f"HTTP {response.status_code}", str(problem.get("type", "about:blank"))]
    title, detail = problem.get("title"), problem.get("detail")
    if title:
        parts.append(f"{title!r}")
    text = " ".join(parts)
    if detail:
        text += f": {str(detail)[:300]}"
    errors = problem.get("errors")
    if isinstance(errors, list) and errors and isinstance(errors[0], dict):
        first = errors[0]
        where = ".".join(str(p) for p in first.get("loc") or [])
        text += f" (first error: {where + ' ' if where else ''}{str(first.get('msg', ''))[:200]})"
    return text


class RefusalRun:
    """Consecutive refusals alike (same status and problem type), reported once per run.

    ``refused`` returns True when the run reaches ``limit`` (the feed should stop); a
    different answer ends the run and prints its one line.
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.key: tuple[int, str] | None = None
        self.count = 0
        self.first_passage: str | None = None
        self.description = ""

    def refused(self, response: httpx.Response, passage_id: str) -> bool:
        key = (response.status_code, str(_problem(response).get("type", "")))
        if key != self.key:
            self.flush()
            self.key, self.count, self.first_passage = key, 0, passage_id
            self.description = describe_answer(response)
        self.count += 1
        if not 400 <= response.status_code < 500:
            self.flush()  # a 5xx past its retries: not a pattern of the passages; said at once
            return False
        return self.limit > 0 and self.count >= self.limit

    def accepted(self) -> None:
        self.flush()

    def flush(self) -> None:
        if self.key is not None and self.count:
            print(f"\n{self.line()}", file=sys.stderr)
        self.key, self.count = None, 0

    def line(self) -> str:
        if self.count > 1:
            return f"shm-sim: {self.count} passages from {self.first_passage} on refused: {self.description}"
        return f"shm-sim: passage {self.first_passage} refused: {self.description}"

    def stop_line(self) -> str:
        return (
            f"shm-sim: stopping: {self.count} consecutive passages (from {self.first_passage}) refused alike: "
            f"{self.description}"
        )


def summary_document(
    bridge_id: int | None,
    sent: int,
    accepted: int,
    replayed: int,
    refused: dict[str, int],
    elapsed_s: float,
    stopped_reason: str,
) -> dict[str, Any]:
    """The feed's final summary (the last line on stdout, JSON).

    ``sent``: passages posted; ``accepted``: new (202); ``replayed``: recognised repeats (200);
    ``refused``: the others by final HTTP status; ``stopped_reason``: ``count_reached``,
    ``repeated_refusals`` or ``registration_refused``.
    """
    return {
        "bridge_id": bridge_id,
        "sent": sent,
        "accepted": accepted,
        "replayed": replayed,
        "refused": dict(sorted(refused.items())),
        "elapsed_s": round(elapsed_s, 3),
        "stopped_reason": stopped_reason,
    }


def post_with_retry(
    client: httpx.Client, url: str, body: dict[str, Any], retries: int, backoff_s: float
) -> httpx.Response:
    """POST ``body``; retry network errors, 429 and 5xx with the SAME body (same passage_id).

    Returns the first answer that is neither a 429 nor a 5xx, or the last answer once the
    retries are spent; a network error on the last try is raised.
    """
    import httpx

    for attempt in range(retries + 1):
        try:
            response = client.post(url, json=body)
        except httpx.TransportError as error:
            if attempt == retries:
                raise
            print(f"shm-sim: {type(error).__name__} on {url}, retry {attempt + 1}/{retries}", file=sys.stderr)
        else:
            if response.status_code < 500 and response.status_code != 429:
                return response
            if attempt == retries:
                return response
            print(
                f"shm-sim: HTTP {response.status_code} on {url}, retry {attempt + 1}/{retries}",
                file=sys.stderr,
            )
        time.sleep(backoff_s * 2**attempt)
    raise AssertionError("unreachable")


def _http_client(timeout_s: float) -> httpx.Client:
    """The HTTP client of the feed (a seam for tests, which swap in a mock transport)."""
    import httpx

    return httpx.Client(timeout=timeout_s)


def is_network_error(error: BaseException) -> bool:
    """Whether ``error`` is the feed's network failure once its retries are spent."""
    import httpx

    return isinstance(error, (httpx.TransportError, OSError))


def _beat(options: FeedOptions) -> None:
    if options.heartbeat_file:
        Path(options.heartbeat_file).touch()


def build_baseline(
    client: httpx.Client,
    base: str,
    bridge_id: int,
    period: tuple[datetime, datetime],
    name: str,
    options: FeedOptions,
) -> bool:
    """Build and activate a baseline over ``period`` = [start, end); True once it is active.

    A 409 naming ``unprocessed`` passages means the worker has not caught up: wait for the
    answer's ``Retry-After`` and ask again, up to ``options.baseline_wait_s``. The same request
    again is answered with the stored baseline (200), so a retry never builds a second one.
    """
    body = {"name": name, "start": _iso(period[0]), "end": _iso(period[1]), "activate": True}
    url = f"{base}/v1/bridges/{bridge_id}/baselines"
    deadline = time.monotonic() + options.baseline_wait_s
    while True:
        response = post_with_retry(client, url, body, options.retries, options.backoff_s)
        _beat(options)
        if response.status_code in (200, 201):
            baseline = response.json()
            message = {"baseline_id": baseline.get("id"), "n_passages": baseline.get("n_passages")}
            print(json.dumps(message) if options.json_output else f"\nbaseline active: {message}")
            return True
        waiting = response.status_code == 409 and "unprocessed" in _json_or_empty(response)
        if not waiting or time.monotonic() > deadline:
            print(
                f"\nshm-sim: building the baseline failed: HTTP {response.status_code} {response.text[:500]}",
                file=sys.stderr,
            )
            return False
        time.sleep(_retry_after_s(response))


def _iso(moment: datetime) -> str:
    return moment.astimezone(UTC).isoformat().replace("+00:00", "Z")


def _json_or_empty(response: httpx.Response) -> dict[str, Any]:
    try:
        document = response.json()
    except ValueError:
        return {}
    return document if isinstance(document, dict) else {}


def _retry_after_s(response: httpx.Response) -> float:
    try:
        return min(max(float(response.headers.get("retry-after", "2")), 0.5), 30.0)
    except ValueError:
        return 2.0


def run_feed(built: scen.BuiltScenario, options: FeedOptions) -> int:
    """Register (optionally) and send the passages; returns the command's exit status.

    0 when every passage was accepted or recognised as a repeat, 1 when the registration or a
    passage was refused, 2 without a bridge id. Network errors past the retries are raised.
    """
    scenario = built.scenario
    base = options.url.rstrip("/")
    rng = np.random.default_rng(options.seed)
    prefix = options.id_prefix or f"sim-{options.seed}-{datetime.now(UTC):%Y%m%dT%H%M%S}"
    started = time.monotonic()
    sent = {"sent": 0, "accepted": 0, "replayed": 0}
    refused: dict[str, int] = {}
    refusals = RefusalRun(options.stop_after_refusals)
    stopped_reason = "count_reached"
    measured: list[datetime] = []
    baseline_ok = True
    _beat(options)
    with _http_client(options.timeout_s) as client:
        if options.api_key:
            client.headers["Authorization"] = f"Bearer {options.api_key}"
        bridge_id = options.bridge_id
        if options.register:
            body = bridge_registration(built, options.name, options.window_s, options.velocity_bin_m_s)
            response = post_with_retry(client, f"{base}/v1/bridges", body, options.retries, options.backoff_s)
            if response.status_code not in (200, 201):  # 200: the same registration, already there
                print(f"shm-sim: registering the bridge failed: {describe_answer(response)}", file=sys.stderr)
                summary = summary_document(
                    None, 0, 0, 0, {}, time.monotonic() - started, "registration_refused"
                )
                print(json.dumps(summary))
                return 1
            bridge_id = response.json()["id"]
            print(
                json.dumps({"bridge_id": bridge_id})
                if options.json_output
                else f"registered bridge {bridge_id}"
            )
        if bridge_id is None:
            print("shm-sim: give --bridge-id or --register", file=sys.stderr)
            return 2
        bar = ProgressBar(options.count, enabled=options.progress)
        for index in range(options.count):
            speed = float(rng.uniform(options.speed_min_m_s, options.speed_max_m_s))
            result = built.run(speed)
            noise_seed = (
                None if scenario.noise.seed is None else scenario.noise.seed + options.seed * 100_003 + index
            )
            noise = output.MeasurementNoise(
                scenario.noise.std_microstrain, scenario.noise.relative_to_peak, noise_seed
            )
            # With start_at the bodies are a pure function of the options, so that a re-run
            # with the same id_prefix is recognised by the service as the same passages.
            measured_at = (
                None
                if options.start_at is None
                else options.start_at + timedelta(seconds=index * options.interval_s)
            )
            passage = output.passage_document(
                result,
                built.vehicle,
                passage_id=f"{prefix}-{index:06d}",
                measured_at=measured_at,
                noise=noise,
                downsample=scenario.downsample,
                temperature_c=options.temperature_c,
                lane=options.lane,
            )
            response = post_with_retry(
                client,
                f"{base}/v1/bridges/{bridge_id}/passages",
                passage,
                options.retries,
                options.backoff_s,
            )
            sent["sent"] += 1
            if response.status_code in (200, 202):
                sent["accepted" if response.status_code == 202 else "replayed"] += 1
                refusals.accepted()
                measured.append(datetime.fromisoformat(str(passage["measured_at"]).replace("Z", "+00:00")))
            else:
                status = str(response.status_code)
                refused[status] = refused.get(status, 0) + 1
                if refusals.refused(response, str(passage["passage_id"])):
                    print(f"\n{refusals.stop_line()}", file=sys.stderr)
                    stopped_reason = "repeated_refusals"
                    break
            bar.update(f"{speed:.2f} m/s")
            _beat(options)
            if options.baseline_after and index + 1 == options.baseline_after:
                if measured:
                    period = (min(measured), max(measured) + timedelta(seconds=1))
                    baseline_ok = build_baseline(
                        client, base, bridge_id, period, f"{prefix}-baseline", options
                    )
                else:
                    baseline_ok = False
                    print("\nshm-sim: no passage accepted; no baseline built", file=sys.stderr)
            if options.rate_per_s > 0 and index + 1 < options.count:
                time.sleep(1.0 / options.rate_per_s)
        if stopped_reason != "repeated_refusals":
            refusals.flush()
    summary = summary_document(
        bridge_id,
        sent["sent"],
        sent["accepted"],
        sent["replayed"],
        refused,
        time.monotonic() - started,
        stopped_reason,
    )
    print(json.dumps(summary))
    return 0 if not refused and baseline_ok else 1
