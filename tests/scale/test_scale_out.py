"""Scale-out on PostgreSQL: processes that share nothing but the database.

Four worker processes over 2,000 passages process each exactly once and leave the DI that
a recomputation from scratch gives; two API processes answer the same, keys included
(each has its own key cache, and a key created through one works on the other).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select

from app.clock import utc_now
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import Bridge, DamageWindow, Passage, PassageDaf, WindowAccumulator
from app.services.baselines import create_baseline
from app.worker.loop import Worker
from tests.api.helpers import MEASURED_AT
from tests.factories import T0, fleet, make_bridge
from tests.scratch import di_from_scratch
from tests.synthetic import bridge_body, passage_body

pytestmark = [pytest.mark.slow, pytest.mark.postgres]
ROOT = Path(__file__).resolve().parents[2]
DAY = timedelta(days=1)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _wait_for(predicate, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return False


def _processed(factory) -> int:  # type: ignore[no-untyped-def]
    with unit_of_work(factory, read_only=True) as session:
        return int(
            session.scalar(select(func.count()).select_from(Passage).where(Passage.status == "processed"))
            or 0
        )


def test_four_worker_processes_process_each_passage_once_and_the_di_equals_scratch(postgres_url: str) -> None:
    n_baseline, n_later = 200, 1800
    engine = build_engine(postgres_url)
    factory = session_factory(engine)
    settings = Settings(database_url=postgres_url)
    with unit_of_work(factory) as session:
        bridge = make_bridge(session)
        bridge_id = bridge.id
        fleet(session, bridge, n_baseline, T0, DAY / n_baseline, prefix="h", seed=1)
    Worker(factory, settings).drain()
    with unit_of_work(factory) as session:
        create_baseline(
            session,
            session.get(Bridge, bridge_id),
            name="healthy",
            start=T0,
            end=T0 + DAY,
            vehicle_class=None,
            activate=True,
            include_multiple_presence=False,
            now=utc_now(),
        )
        fleet(
            session, session.get(Bridge, bridge_id), n_later, T0 + DAY, 9 * DAY / n_later, prefix="w", seed=2
        )

    env = os.environ | {
        "SHM_DATABASE_URL": postgres_url,
        "SHM_WORKER_BATCH_SIZE": "10",
        "SHM_LOG_LEVEL": "WARNING",
    }
    workers = [
        subprocess.Popen(
            [sys.executable, "-m", "app.cli", "worker"], env=env, cwd=ROOT, stderr=subprocess.PIPE
        )
        for _ in range(4)
    ]
    try:
        done = _wait_for(lambda: _processed(factory) == n_baseline + n_later, 240)
    finally:
        for process in workers:
            process.terminate()
        for process in workers:
            process.wait(timeout=60)
    assert done, "the four workers did not finish in 4 minutes"
    assert all(p.returncode == 0 for p in workers), [p.stderr.read().decode()[-500:] for p in workers]

    n = n_baseline + n_later
    with unit_of_work(factory, read_only=True) as session:
        assert session.scalar(select(func.count()).select_from(PassageDaf)) == 15 * n
        assert session.scalar(select(func.sum(WindowAccumulator.count))) == 15 * n
        assert session.scalar(select(func.sum(DamageWindow.n_passages))) == n
        assert session.scalar(select(func.max(Passage.attempts))) == 1
        bridge = session.get(Bridge, bridge_id)
        scratch = di_from_scratch(session, bridge, bridge.active_baseline_id)
        windows = list(session.scalars(select(DamageWindow).where(DamageWindow.bridge_id == bridge_id)))
        assert len(windows) == 10
        for window in windows:
            assert window.di_percent == pytest.approx(scratch[window.window_start].di_percent, rel=1e-9)
    engine.dispose()


@pytest.fixture
def two_apis(postgres_url: str) -> Iterator[list[str]]:
    processes, urls = [], []
    for _ in range(2):
        port = _free_port()
        env = os.environ | {"SHM_DATABASE_URL": postgres_url, "SHM_KEY_CACHE_TTL_S": "0"}
        processes.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "uvicorn",
                    "app.main:create_app",
                    "--factory",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--log-level",
                    "warning",
                ],
                cwd=ROOT,
                env=env,
            )
        )
        urls.append(f"http://127.0.0.1:{port}")
    try:
        for url, process in zip(urls, processes, strict=True):

            def up(url: str = url) -> bool:
                try:
                    return httpx.get(url + "/healthz", timeout=1).status_code == 200
                except httpx.HTTPError:
                    return False

            assert _wait_for(up, 30) and process.poll() is None, "an API process did not start"
        yield urls
    finally:
        for process in processes:
            process.terminate()
            process.wait(timeout=15)


def test_two_api_processes_give_the_same_answers(two_apis: list[str]) -> None:
    first, second = (httpx.Client(base_url=url, timeout=30) for url in two_apis)
    with first, second:
        bridge = first.post("/v1/bridges", json=bridge_body()).json()
        assert second.post("/v1/bridges", json=bridge_body()).status_code == 200  # the same bridge
        admin_key = first.post("/v1/keys", json={"name": "ops", "role": "admin"}).json()["key"]
        auth = {"Authorization": f"Bearer {admin_key}"}
        body = passage_body("p-1", MEASURED_AT, 20.0)
        created = first.post(f"/v1/bridges/{bridge['id']}/passages", json=body, headers=auth)
        replay = second.post(f"/v1/bridges/{bridge['id']}/passages", json=body, headers=auth)
        assert (created.status_code, replay.status_code) == (202, 200)
        assert created.json()["id"] == replay.json()["id"]
        for path in (
            "/v1/bridges",
            f"/v1/bridges/{bridge['id']}",
            f"/v1/passages/{created.json()['id']}",
            f"/v1/bridges/{bridge['id']}/damage-index",
        ):
            a, b = first.get(path, headers=auth), second.get(path, headers=auth)
            assert a.status_code == b.status_code == 200 and a.json() == b.json(), path
        key_id = first.get("/v1/keys", headers=auth).json()["items"][0]["id"]
        vendor = first.post(
            "/v1/keys", json={"name": "v", "role": "vendor", "bridge_ids": [bridge["id"]]}, headers=auth
        ).json()["key"]
        assert (
            second.get(
                f"/v1/bridges/{bridge['id']}/passages", headers={"Authorization": f"Bearer {vendor}"}
            ).status_code
            == 200
        )
        assert second.get("/v1/bridges").status_code == 401  # keys exist now: both processes require them
        assert first.post(f"/v1/keys/{key_id}/revoke", headers=auth).status_code == 200
        assert second.get("/v1/bridges", headers=auth).status_code == 401  # revoked everywhere (TTL 0 here)


def _listening_pids(port: int) -> set[int]:
    """Processes with a listening socket on `port` (``ss``, as root or for one's own processes)."""
    listing = subprocess.run(
        ["ss", "-ltnpH", f"sport = :{port}"], capture_output=True, text=True, check=True
    ).stdout
    return {
        int(field.split("=", 1)[1]) for field in listing.replace(",", " ").split() if field.startswith("pid=")
    }


def test_api_processes_with_reuse_port_share_one_port(postgres_url: str) -> None:
    """Two `shm serve --reuse-port` on one port both listen and both answer: new connections
    keep being answered while either one is stopped."""
    port = _free_port()
    env = os.environ | {"SHM_DATABASE_URL": postgres_url, "SHM_LOG_LEVEL": "WARNING"}
    command = [sys.executable, "-m", "app.cli", "serve", "--no-worker", "--no-migrate", "--reuse-port"]
    command += ["--host", "127.0.0.1", "--port", str(port)]
    processes = [subprocess.Popen(command, cwd=ROOT, env=env) for _ in range(2)]
    try:
        pids = {process.pid for process in processes}
        assert _wait_for(lambda: _listening_pids(port) == pids, 30), "both processes must listen"
        answers = []
        for process in processes:
            for _ in range(20):  # each a new connection, to whichever process the kernel picks
                answers.append(httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=5).status_code)
            process.terminate()
            process.wait(timeout=15)
            if process is processes[0]:
                assert _wait_for(lambda: _listening_pids(port) == {processes[1].pid}, 15)
        assert answers == [200] * 40
    finally:
        for process in processes:
            if process.poll() is None:
                process.terminate()
                process.wait(timeout=15)


def test_a_reuse_port_socket_is_tcp_so_asyncio_turns_nagle_off() -> None:
    """asyncio sets TCP_NODELAY only on sockets whose protocol is IPPROTO_TCP (accepted ones
    inherit the listener's); with protocol 0 responses waited for delayed ACKs."""
    from app.api.server import reuse_port_socket

    with reuse_port_socket("127.0.0.1", 0) as sock:
        assert (sock.family, sock.type, sock.proto) == (
            socket.AF_INET,
            socket.SOCK_STREAM,
            socket.IPPROTO_TCP,
        )
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT) == 1
