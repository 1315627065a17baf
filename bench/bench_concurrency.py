"""200 concurrent clients mixing reads and ingestion against one ``shm serve`` (embedded worker).

One real ``shm serve`` process (API + embedded worker, the default setup) on loopback, against a
fresh SQLite file or PostgreSQL database. First the queue is filled with passages (15 sensors x
500 samples) through a server without a worker; then the service starts with its worker and:

1. idle: nothing but the worker runs for ``--idle-seconds``; its rate is the baseline;
2. loaded: ``--clients`` asyncio clients (one connection each, 10 s timeout per request) loop
   for ``--seconds`` over GET bridge (40 %), GET passage list (20 %), GET one passage (10 %),
   POST passage (20 %) and POST batch of 5 (10 %); a client answered 503 waits Retry-After
   (capped at 1 s), as a vendor would;
3. idle again for ``--idle-seconds``: the baseline is the mean of the two idle rates, since the
   machine's other jobs move the idle rate by a factor of two from one minute to the next.

Printed: answered / unanswered (no complete answer within 10 s, connection error: the target is zero), status counts,
503s without Retry-After, other 5xx, p50/p99/max latency, the worker's passages/s idle vs loaded
(target: loaded within 50 % of idle). The worker's rate is counted every second from the
database and only while the queue is deep (over `DEEP_QUEUE` passages): once the queue runs dry
the rate is the supply's, not the worker's (with a 12,000-passage prefill and a worker at
~900 passages/s idle, the queue ran dry during the load and the ratio read 0.12). The CPU each
party used in each phase (the API process, its worker child, every PostgreSQL process on the
machine, this client) is printed in cores, so a starved worker is seen as such. The clients
share the machine's two cores with the server; the load average is printed.

Run: ``.venv/bin/python bench/bench_concurrency.py [--seconds 60] [--clients 200]
[--database sqlite|postgresql] [--idle-seconds 10] [--prefill 40000]``
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import contextlib

import httpx
import orjson
from shm_server import ShmServer
from sqlalchemy import Engine, create_engine, func, select
from sqlalchemy.pool import NullPool

from app.db.migrate import upgrade_to_head
from app.db.models import Passage
from tests.synthetic import bridge_body, passage_body

N_SAMPLES = 500
PLACEHOLDER = b"PASSAGE-ID-PLACEHOLDER"
TIMEOUT_S = 10.0
TARGET_WORKER_SHARE = 0.5
#: The worker's rate counts only while more than this many passages wait (a full claim and more).
DEEP_QUEUE = 500
CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
KINDS = (
    (0.4, "GET bridge"),
    (0.6, "GET list"),
    (0.7, "GET passage"),
    (0.9, "POST passage"),
    (1.01, "POST batch"),
)


def templates(n: int = 40) -> list[bytes]:
    """Distinct passage bodies with a placeholder id (replaced per request), serialised once."""
    return [
        orjson.dumps(
            passage_body(
                PLACEHOLDER.decode(),
                "2026-12-01T08:15:02.120Z",
                12.0 + k * 0.4,
                n_samples=N_SAMPLES,
                decimals=4,
                noise_microstrain=0.2,
                seed=k,
            )
        )
        for k in range(n)
    ]


class RawConnection:
    """A minimal HTTP/1.1 keep-alive client on one connection (pre-built bytes, no parsing beyond
    the status and headers): httpx spent twice the server's CPU here and made the client the
    bottleneck of a 2-core machine. A request on a kept-alive connection that the server closed
    (its keep-alive timeout) is sent again once on a new connection, as HTTP clients do."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def request(self, method: str, path: str, body: bytes | None = None) -> tuple[int, dict[str, str]]:
        reused = self.writer is not None
        try:
            return await self._request(method, path, body)
        except (ConnectionError, asyncio.IncompleteReadError, IndexError, ValueError):
            await self.close()
            if not reused:
                raise
            return await self._request(method, path, body)

    async def _request(self, method: str, path: str, body: bytes | None) -> tuple[int, dict[str, str]]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        assert self.reader is not None
        head = f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
        if body is not None:
            head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
        self.writer.write((head + "\r\n").encode())
        if body is not None:
            self.writer.write(body)
        await self.writer.drain()
        status = int((await self.reader.readline()).split()[1])
        headers: dict[str, str] = {}
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode("latin-1").partition(":")
            headers[name.strip().lower()] = value.strip()
        await self.reader.readexactly(int(headers.get("content-length", "0")))
        if headers.get("connection", "").lower() == "close":
            await self.close()
        return status, headers

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            with contextlib.suppress(ConnectionError):
                await self.writer.wait_closed()
        self.reader = self.writer = None


class Counts:
    def __init__(self) -> None:
        self.status: Counter[int | str] = Counter()
        self.latencies_s: list[float] = []
        self.no_retry_after = 0
        self.by_kind: dict[str, list[float]] = {}
        self.unanswered_by_kind: Counter[str] = Counter()


def status_counts(url: str) -> tuple[int, int]:
    """(processed or rejected, queued or processing) passages, by a fresh connection."""
    engine = create_engine(url)
    try:
        return _status_counts(engine)
    finally:
        engine.dispose()


def _status_counts(engine: Engine) -> tuple[int, int]:
    with engine.connect() as connection:
        rows = dict(connection.execute(select(Passage.status, func.count()).group_by(Passage.status)).all())
    done = rows.get("processed", 0) + rows.get("rejected", 0)
    return int(done), int(rows.get("queued", 0) + rows.get("processing", 0))


class QueueSampler:
    """(monotonic time, done, queued) every `interval_s` in a thread, on one connection."""

    def __init__(self, url: str, interval_s: float = 1.0) -> None:
        self.engine = (
            create_engine(url, poolclass=NullPool) if url.startswith("sqlite") else create_engine(url)
        )
        self.interval_s = interval_s
        self.samples: list[tuple[float, int, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while True:
            done, queued = _status_counts(self.engine)
            self.samples.append((time.monotonic(), done, queued))
            if self._stop.wait(self.interval_s):
                break
        done, queued = _status_counts(self.engine)
        self.samples.append((time.monotonic(), done, queued))

    def __enter__(self) -> QueueSampler:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.engine.dispose()

    def deep_rate(self) -> tuple[float, float, int]:
        """(passages/s, seconds, queue at the end) over the samples while the queue stayed deep."""
        first = self.samples[0]
        last = first
        for sample in self.samples[1:]:
            if last[2] <= DEEP_QUEUE:
                break
            last = sample
        seconds = last[0] - first[0]
        return ((last[1] - first[1]) / seconds if seconds > 0 else float("nan")), seconds, last[2]


def cpu_s(pid: int) -> float:
    """utime + stime of a process (its threads included), s; 0 once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S


def children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def postgres_cpu_s() -> dict[int, float]:
    """CPU of every PostgreSQL process on the machine (the server's backends among them), by pid."""
    found: dict[int, float] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if (entry / "comm").read_text().startswith("postgres"):
                    found[int(entry.name)] = cpu_s(int(entry.name))
            except OSError:
                continue
    return found


class CpuMeter:
    """CPU used by the API process, its worker child, PostgreSQL and this client between marks.

    PostgreSQL's is summed per process over those alive at the second mark (a backend that ended
    between the marks is missed, one that started is counted whole)."""

    def __init__(self, server_pid: int) -> None:
        self.server_pid = server_pid
        self.worker_pids = children(server_pid)

    def read(self) -> tuple[float, dict[str, float], dict[int, float]]:
        return (
            time.monotonic(),
            {
                "api": cpu_s(self.server_pid),
                "worker": sum(cpu_s(p) for p in self.worker_pids),
                "client": time.process_time(),
            },
            postgres_cpu_s(),
        )

    @staticmethod
    def cores(
        before: tuple[float, dict[str, float], dict[int, float]],
        after: tuple[float, dict[str, float], dict[int, float]],
    ) -> str:
        seconds = after[0] - before[0]
        used = {k: after[1][k] - before[1][k] for k in before[1]}
        used["postgres (all)"] = sum(cpu - before[2].get(pid, 0.0) for pid, cpu in after[2].items())
        return ", ".join(f"{k} {v / seconds:.2f}" for k, v in used.items())


async def prefill(base_url: str, bodies: list[bytes], n: int, senders: int = 3) -> None:
    starts = iter(range(0, n, 100))

    async def sender(client: httpx.AsyncClient) -> None:
        for start in starts:
            items = [
                bodies[(start + k) % len(bodies)].replace(PLACEHOLDER, f"pre-{start + k}".encode())
                for k in range(min(100, n - start))
            ]
            payload = b'{"passages":[' + b",".join(items) + b"]}"
            response = await client.post(
                "/v1/bridges/1/passages/batch", content=payload, headers={"content-type": "application/json"}
            )
            response.raise_for_status()

    async with httpx.AsyncClient(base_url=base_url, timeout=120) as client:
        await asyncio.gather(*(sender(client) for _ in range(senders)))


async def load(base_url: str, bodies: list[bytes], n_clients: int, seconds: float) -> Counts:
    counts = Counts()
    stop_at = time.monotonic() + seconds
    host, port = base_url.removeprefix("http://").split(":")

    def kind_of(roll: float) -> str:
        return next(name for bound, name in KINDS if roll < bound)

    async def request(
        client: RawConnection, roll: float, rng: random.Random, c: int, k: int
    ) -> tuple[int, dict[str, str]]:
        if roll < 0.4:
            return await client.request("GET", "/v1/bridges/1")
        if roll < 0.6:
            return await client.request("GET", "/v1/bridges/1/passages?limit=20")
        if roll < 0.7:
            return await client.request("GET", f"/v1/passages/{rng.randint(1, 500)}")
        if roll < 0.9:
            body = bodies[k % len(bodies)].replace(PLACEHOLDER, f"c{c}-{k}".encode())
            return await client.request("POST", "/v1/bridges/1/passages", body)
        items = [
            bodies[(k + j) % len(bodies)].replace(PLACEHOLDER, f"c{c}-{k}-b{j}".encode()) for j in range(5)
        ]
        payload = b'{"passages":[' + b",".join(items) + b"]}"
        return await client.request("POST", "/v1/bridges/1/passages/batch", payload)

    async def client_loop(c: int) -> None:
        rng = random.Random(c)
        client = RawConnection(host, int(port))
        k = 0
        while time.monotonic() < stop_at:
            k += 1
            roll = rng.random()
            kind = kind_of(roll)
            started = time.monotonic()
            try:
                status, headers = await asyncio.wait_for(request(client, roll, rng, c, k), TIMEOUT_S)
            except (OSError, asyncio.IncompleteReadError, TimeoutError, IndexError, ValueError) as exc:
                await client.close()
                counts.status[type(exc).__name__] += 1
                counts.unanswered_by_kind[kind] += 1
                counts.latencies_s.append(time.monotonic() - started)
                continue
            counts.latencies_s.append(time.monotonic() - started)
            counts.by_kind.setdefault(kind, []).append(time.monotonic() - started)
            counts.status[status] += 1
            if status == 503:
                retry_after = headers.get("retry-after")
                if retry_after is None or not retry_after.isdigit():
                    counts.no_retry_after += 1
                else:
                    await asyncio.sleep(min(float(retry_after), 1.0))
        await client.close()

    await asyncio.gather(*(client_loop(c) for c in range(n_clients)))
    return counts


def wait_for_worker(url: str, timeout_s: float = 60.0) -> None:
    """Until the embedded worker (a child process: a few seconds of imports) has processed one."""
    done, _ = status_counts(url)
    deadline = time.monotonic() + timeout_s
    while status_counts(url)[0] == done:
        if time.monotonic() > deadline:
            raise RuntimeError("the embedded worker did not start")
        time.sleep(0.2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--clients", type=int, default=200)
    parser.add_argument("--idle-seconds", type=float, default=10.0)
    parser.add_argument(
        "--prefill",
        type=int,
        default=40_000,
        help="passages queued before the worker starts (enough that the queue stays deep)",
    )
    parser.add_argument("--database", choices=["sqlite", "postgresql"], default="sqlite")
    parser.add_argument(
        "--server-env",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an environment variable for the measured server, e.g. SHM_EMBEDDED_API_NICE=0 for "
        "the API at the worker's priority (as before it yielded)",
    )
    args = parser.parse_args()
    load1, load5, load15 = os.getloadavg()
    print(f"load before: {load1:.2f} {load5:.2f} {load15:.2f} (1/5/15 min), {os.cpu_count()} cores")
    bodies = templates()
    with tempfile.TemporaryDirectory() as tmp:
        pg_name = None
        if args.database == "postgresql":
            from pg_scratch import create_database, drop_database

            pg_name, url = create_database("shm_bench_concurrency")
        else:
            url = f"sqlite:///{Path(tmp) / 'bench.sqlite3'}"
            upgrade_to_head(url)
        try:
            filler = ShmServer(url, worker=False)
            try:
                assert (
                    httpx.post(filler.base_url + "/v1/bridges", json=bridge_body(), timeout=30).status_code
                    == 201
                )
                started = time.monotonic()
                asyncio.run(prefill(filler.base_url, bodies, args.prefill))
                print(f"prefilled {args.prefill} passages in {time.monotonic() - started:.1f} s")
            finally:
                filler.stop()

            server_env = dict(item.split("=", 1) for item in args.server_env)
            server = ShmServer(url, worker=True, env=server_env)
            try:
                wait_for_worker(url)
                meter = CpuMeter(server.process.pid)
                idle_cpu = [meter.read()]
                with QueueSampler(url) as idle:
                    time.sleep(args.idle_seconds)
                idle_cpu.append(meter.read())
                idle_before = idle.deep_rate()
                started = time.monotonic()
                loaded_cpu = [meter.read()]
                with QueueSampler(url) as loaded:
                    counts = asyncio.run(load(server.base_url, bodies, args.clients, args.seconds))
                loaded_cpu.append(meter.read())
                loaded_s = time.monotonic() - started
                loaded_rate, loaded_span_s, loaded_queue = loaded.deep_rate()
                ready = httpx.get(server.base_url + "/readyz", timeout=10)
                with QueueSampler(url) as idle_again:
                    time.sleep(args.idle_seconds)
                idle_after = idle_again.deep_rate()
            finally:
                server.stop()
        finally:
            if pg_name is not None:
                drop_database(pg_name)

    answered = sum(n for key, n in counts.status.items() if isinstance(key, int))
    unanswered = sum(n for key, n in counts.status.items() if isinstance(key, str))
    other_5xx = sum(
        n for key, n in counts.status.items() if isinstance(key, int) and key >= 500 and key != 503
    )
    latencies = sorted(counts.latencies_s)
    p50 = statistics.median(latencies)
    p99 = latencies[int(0.99 * (len(latencies) - 1))]
    load1, load5, load15 = os.getloadavg()
    print(
        f"database: {args.database}; {args.clients} clients for {loaded_s:.1f} s; load after: {load1:.2f} {load5:.2f} {load15:.2f}"
        + (f"; server env {' '.join(args.server_env)}" if args.server_env else "")
    )
    print(
        f"requests: {answered + unanswered}; answered {answered}; unanswered after {TIMEOUT_S:.0f} s: {unanswered} (target 0)"
    )
    print("status counts: " + ", ".join(f"{key}: {n}" for key, n in sorted(counts.status.items(), key=str)))
    print(f"503 without Retry-After: {counts.no_retry_after}; other 5xx: {other_5xx} (targets 0)")
    print(f"latency s: p50 {p50:.3f}, p99 {p99:.3f}, max {latencies[-1]:.3f}")
    for _bound, kind in KINDS:
        times = sorted(counts.by_kind.get(kind, [0.0]))
        print(
            f"  {kind:13s} answered {len(counts.by_kind.get(kind, [])):5d}, unanswered "
            f"{counts.unanswered_by_kind[kind]:4d}, p50 {statistics.median(times):.3f} s, max {times[-1]:.3f} s"
        )
    measured = [rate for rate, span_s, _ in (idle_before, idle_after) if span_s > 0]
    idle_rate = sum(measured) / len(measured) if measured else float("nan")
    share = loaded_rate / idle_rate if idle_rate else float("nan")
    print(
        f"embedded worker passages/s while over {DEEP_QUEUE} queued: idle {idle_before[0]:.1f} before "
        f"(over {idle_before[1]:.0f} s) and {idle_after[0]:.1f} after (over {idle_after[1]:.0f} s, "
        f"queue then {idle_after[2]}), loaded {loaded_rate:.1f} "
        f"(over {loaded_span_s:.0f} s, queue then {loaded_queue}); "
        f"loaded/idle {share:.2f} (target >= {TARGET_WORKER_SHARE:.2f})"
    )
    if loaded_span_s < 0.5 * loaded_s or min(idle_before[1], idle_after[1]) < 0.5 * args.idle_seconds:
        print("note: the queue ran dry early in a phase; raise --prefill for a longer measurement")
    print(f"CPU, cores: idle: {CpuMeter.cores(*idle_cpu)}")
    print(f"CPU, cores: loaded: {CpuMeter.cores(*loaded_cpu)}")
    print(f"readyz after the load: {ready.status_code} {ready.text[:200]}")


if __name__ == "__main__":
    main()
