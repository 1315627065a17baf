"""Against a real ``shm serve`` process: concurrency, connection timeouts, uvicorn's own errors.

Each test starts the service as an operator does (``python -m app.cli serve``, with its
embedded worker) on loopback, on SQLite and PostgreSQL, and bounds every wait; the malformed
requests share one service between them.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from tests.api.helpers import MEASURED_AT, at
from tests.synthetic import bridge_body, passage_body

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = 240  # just over one filter span at 1000 Hz and f1 = 4.24 Hz (235 samples)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextmanager
def shm_serve(database_url: str, tmp_path: Path, **env: str) -> Iterator[tuple[str, int, int]]:
    """``shm serve`` on a free loopback port; yields (base URL, port, pid)."""
    port = _free_port()
    environment = os.environ | {"SHM_DATABASE_URL": database_url, "SHM_LOG_LEVEL": "WARNING"} | env
    log = (tmp_path / f"server-{port}.log").open("wb")
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--no-migrate", "--port", str(port)],
        cwd=ROOT,
        env=environment,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    base_url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(base_url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "server did not start"
            assert process.poll() is None, "server exited"
            time.sleep(0.1)
        yield base_url, port, process.pid
    finally:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hung shutdown
            process.kill()
            process.wait(timeout=5)
        log.close()


async def _mixed_requests(base_url: str, bridge_id: int, n_requests: int) -> list[int | str]:
    """`n_requests` concurrent requests, reads and writes mixed; each status or the failure."""
    limits = httpx.Limits(max_connections=n_requests + 10, max_keepalive_connections=0)
    async with httpx.AsyncClient(base_url=base_url, timeout=10.0, limits=limits) as client:

        async def one(k: int) -> int | str:
            kind = k % 5
            try:
                if kind in (0, 1):
                    response = await client.get(f"/v1/bridges/{bridge_id}")
                elif kind == 2:
                    response = await client.get(f"/v1/bridges/{bridge_id}/passages?limit=50")
                elif kind == 3:
                    body = passage_body(f"load-{k}", at(k), 20.0, n_samples=SAMPLES)
                    response = await client.post(f"/v1/bridges/{bridge_id}/passages", json=body)
                else:
                    body = passage_body(f"load-batch-{k}", at(k), 20.0, n_samples=SAMPLES)
                    response = await client.post(
                        f"/v1/bridges/{bridge_id}/passages/batch", json={"passages": [body]}
                    )
            except httpx.HTTPError as exc:
                return type(exc).__name__
            if response.status_code == 503:
                # The only 5xx allowed: a fast, well-formed refusal that says when to retry.
                assert response.headers["retry-after"].isdigit(), response.headers
                assert response.headers["content-type"].startswith("application/problem+json")
            return response.status_code

        return await asyncio.gather(*(one(k) for k in range(n_requests)))


@pytest.mark.slow
@pytest.mark.alone  # beside another test's processes, fewer than 50 of the 200 were served
def test_200_concurrent_mixed_requests_are_all_answered_within_10_s(
    database_url: str, tmp_path: Path
) -> None:
    # Before the concurrency limit, 100 concurrent GETs froze the service for 30-60 s: threads
    # waited for pooled connections held by requests that waited for a thread.
    with shm_serve(database_url, tmp_path) as (base_url, _port, _pid):
        bridge = httpx.post(base_url + "/v1/bridges", json=bridge_body(), timeout=10).json()
        started = time.monotonic()
        statuses = asyncio.run(_mixed_requests(base_url, bridge["id"], 200))
        elapsed_s = time.monotonic() - started
        counts = Counter(statuses)
        assert set(counts) <= {200, 202, 503}, counts  # no timeout, no other 5xx, no 4xx
        assert elapsed_s < 12.0, (elapsed_s, counts)
        assert counts[200] + counts[202] >= 50, counts  # the service did work, not only refuse
        ready = httpx.get(base_url + "/readyz", timeout=10)
        assert ready.status_code == 200, ready.text
        assert ready.json()["in_flight"] == 0  # every slot was given back
        # And it is not left with a backlog: a request right after is fast.
        quick = time.monotonic()
        assert httpx.get(f"{base_url}/v1/bridges/{bridge['id']}", timeout=10).status_code == 200
        assert time.monotonic() - quick < 2.0


def _closed_within(sock: socket.socket, seconds: float) -> bool:
    """True when the server closes `sock` within `seconds` (reading and dropping any reply)."""
    sock.settimeout(seconds)
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            if sock.recv(65536) == b"":
                return True
    except TimeoutError:
        return False
    except ConnectionResetError:
        return True
    return False


def _read_response(sock: socket.socket, seconds: float) -> bytes:
    sock.settimeout(seconds)
    data = b""
    try:
        while chunk := sock.recv(65536):
            data += chunk
    except TimeoutError:
        pass
    return data


@pytest.mark.slow
def test_idle_half_sent_and_slow_connections_are_closed(database_url: str, tmp_path: Path) -> None:
    # Before: 2,000 idle connections were accepted and none was closed after 75 s.
    env = {"SHM_HEADER_TIMEOUT_S": "1", "SHM_KEEP_ALIVE_TIMEOUT_S": "1", "SHM_BODY_TIMEOUT_S": "1"}
    with shm_serve(database_url, tmp_path, **env) as (base_url, port, _pid):
        bridge = httpx.post(base_url + "/v1/bridges", json=bridge_body(), timeout=10).json()
        idle = socket.create_connection(("127.0.0.1", port))
        half_sent = socket.create_connection(("127.0.0.1", port))
        half_sent.sendall(b"GET /v1/bridges HTTP/1.1\r\nHost: x\r\nX-Slow: ")
        kept_alive = socket.create_connection(("127.0.0.1", port))
        kept_alive.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        slow_body = socket.create_connection(("127.0.0.1", port))
        slow_body.sendall(
            f"POST /v1/bridges/{bridge['id']}/passages HTTP/1.1\r\nHost: x\r\n"
            'Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{"passage_id": '.encode()
        )
        try:
            assert _closed_within(idle, 5.0), "a connection that sends nothing stays open"
            assert _closed_within(half_sent, 5.0), "a half-sent request head stays open"
            assert _closed_within(kept_alive, 5.0), "an idle keep-alive connection stays open"
            reply = _read_response(slow_body, 5.0)
            assert reply.startswith(b"HTTP/1.1 408"), reply[:200]
            assert b"application/problem+json" in reply
        finally:
            for sock in (idle, half_sent, kept_alive, slow_body):
                sock.close()
        assert httpx.get(base_url + "/healthz", timeout=5).status_code == 200


@pytest.fixture(scope="module")
def parse_server(sqlite_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    """One ``shm serve`` for the malformed requests (each on its own connection, none stored):
    its port. Starting one per request took seconds each."""
    directory = tmp_path_factory.mktemp("parse")
    shutil.copyfile(sqlite_template, directory / "shm.sqlite3")
    with shm_serve(f"sqlite:///{directory / 'shm.sqlite3'}", directory) as (_base_url, port, _pid):
        yield port


@pytest.mark.slow
@pytest.mark.parametrize(
    "head",
    [
        b"POST /v1/bridges HTTP/1.1\r\nHost: x\r\nContent-Length: abc\r\n\r\n",
        b"POST /v1/bridges HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\nContent-Length: 7\r\n\r\n",
        b"NOT A REQUEST\r\n\r\n",
    ],
)
def test_a_request_uvicorn_cannot_parse_gets_a_problem_document(parse_server: int, head: bytes) -> None:
    with socket.create_connection(("127.0.0.1", parse_server)) as sock:
        sock.sendall(head)
        reply = _read_response(sock, 5.0)
    status_line, _, rest = reply.partition(b"\r\n")
    assert status_line == b"HTTP/1.1 400 Bad Request", reply[:200]
    headers, _, body = rest.partition(b"\r\n\r\n")
    assert b"content-type: application/problem+json" in headers.lower()
    import json

    document = json.loads(body)
    assert document["status"] == 400 and document["type"].endswith("/malformed-request")


def _children(pid: int) -> list[int]:
    return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.slow
def test_the_embedded_worker_is_a_child_process_that_processes_and_stops_with_the_server(
    sqlite_url: str, tmp_path: Path
) -> None:
    with shm_serve(sqlite_url, tmp_path) as (base_url, _port, pid):
        workers = _children(pid)
        assert len(workers) >= 1  # the worker (and multiprocessing's resource tracker)
        with httpx.Client(base_url=base_url, timeout=10) as client:
            bridge = client.post("/v1/bridges", json=bridge_body()).json()
            body = passage_body("ok", MEASURED_AT, 20.0, n_samples=SAMPLES)
            first = client.post(f"/v1/bridges/{bridge['id']}/passages", json=body)
            again = client.post(f"/v1/bridges/{bridge['id']}/passages", json=body)
            assert (first.status_code, again.status_code) == (202, 200)
            deadline = time.monotonic() + 60
            while (status := client.get(first.headers["location"]).json()["status"]) in (
                "queued",
                "processing",
            ):
                assert time.monotonic() < deadline, "the embedded worker did not process the passage"
                time.sleep(0.2)
            assert status == "processed"
        # The API yields the cores to its worker: every API thread (request threads included)
        # runs SHM_EMBEDDED_API_NICE (10) lower, the worker at the priority it was started with.
        base = os.getpriority(os.PRIO_PROCESS, 0)
        threads = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        assert len(threads) > 1
        assert {os.getpriority(os.PRIO_PROCESS, t) for t in threads} == {min(19, base + 10)}
        assert {os.getpriority(os.PRIO_PROCESS, w) for w in workers} == {base}
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{child}").exists() for child in workers):
        assert time.monotonic() < deadline, "the worker outlived the server"
        time.sleep(0.1)
