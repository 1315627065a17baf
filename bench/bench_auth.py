"""What authentication costs a request: the same GET with keys required and with the service open.

In-process (the ASGI app through httpx's transport, no network), so the difference is the
access layer alone: the bearer header parsed, the key's digest looked up in the cache (a miss
reads the database once per ``SHM_KEY_CACHE_TTL_S``), the rate-limit bucket, the role and the
bridge scope checked. Measured in the same run, alternating: an open service (no key exists),
and the same database with an admin key and ``SHM_REQUIRE_API_KEYS``. Also the first request of
a key (cache miss: one database read) and a wrong key (401).

Target: authentication adds under 0.3 ms per request.
Run: .venv/bin/python bench/bench_auth.py [--requests 2000] [--postgres]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx
from pg_scratch import create_database, drop_database

from app.clock import utc_now
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.migrate import upgrade_to_head
from app.main import create_app
from app.services import keys
from tests.synthetic import bridge_body

TARGET_MS = 0.3


async def time_requests(app, path: str, headers: dict[str, str], n: int) -> list[float]:  # type: ignore[no-untyped-def]
    transport = httpx.ASGITransport(app=app)
    samples = []
    async with httpx.AsyncClient(transport=transport, base_url="http://bench") as client:
        for _ in range(50):  # warm-up
            await client.get(path, headers=headers)
        for _ in range(n):
            samples.append(await _timed_get(client, path, headers))
    return samples


async def time_alternating(
    sides: dict[str, tuple[object, dict[str, str]]], path: str, n: int
) -> dict[str, list[float]]:
    """`n` requests of each side, ms, one of each in turn (the order alternating).

    The machine's speed drifts by up to ~2x within minutes, against a difference of a few
    percent of a request: alternating blocks of 500 requests read -0.25 to +0.26 ms. Request by
    request, a drift falls on both sides alike.
    """
    async with contextlib.AsyncExitStack() as stack:
        clients = {}
        for name, (app, headers) in sides.items():
            transport = httpx.ASGITransport(app=app)  # type: ignore[arg-type]
            client = await stack.enter_async_context(
                httpx.AsyncClient(transport=transport, base_url="http://bench")
            )
            for _ in range(50):  # warm-up
                await client.get(path, headers=headers)
            clients[name] = (client, headers)
        samples: dict[str, list[float]] = {name: [] for name in sides}
        order = list(clients)
        for _ in range(n):
            for name in order:
                client, headers = clients[name]
                samples[name].append(await _timed_get(client, path, headers))
            order.reverse()  # neither side always follows the other
    return samples


async def _timed_get(client: httpx.AsyncClient, path: str, headers: dict[str, str]) -> float:
    started = time.perf_counter()
    response = await client.get(path, headers=headers)
    elapsed_ms = 1e3 * (time.perf_counter() - started)
    assert response.status_code == (401 if "shm_00000000" in str(headers) else 200), response.status_code
    return elapsed_ms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=2000)
    parser.add_argument("--postgres", action="store_true", help="a scratch PostgreSQL database, not SQLite")
    args = parser.parse_args()
    scratches: list[str] = []

    def new_database(label: str) -> str:
        if args.postgres:
            name, url = create_database(f"bench_auth_{label}")
            scratches.append(name)
            return url
        return f"sqlite:///{Path(tempfile.mkdtemp()) / f'{label}.sqlite3'}"

    def seed(url: str, with_key: bool) -> tuple[int, str | None]:
        from app.api.schemas.bridges import BridgeCreate
        from app.services.bridges import create_bridge

        upgrade_to_head(url)
        engine = build_engine(url)
        token = None
        with unit_of_work(session_factory(engine)) as session:
            bridge, _ = create_bridge(session, BridgeCreate.model_validate(bridge_body()), Settings())
            bridge_id = bridge.id
            if with_key:
                _, token = keys.create_key(
                    session,
                    name="bench",
                    role=keys.Role.ADMIN,
                    bridge_ids=None,
                    can_manage_baselines=True,
                    expires_at=None,
                    now=utc_now(),
                )
        engine.dispose()
        return bridge_id, token

    try:
        # Two identical databases: one with no key (the service is open), one with a key.
        open_url, keyed_url = new_database("open"), new_database("keyed")
        bridge_id, _ = seed(open_url, with_key=False)
        _, token = seed(keyed_url, with_key=True)
        open_app = create_app(Settings(database_url=open_url))
        keyed_app = create_app(Settings(database_url=keyed_url, require_api_keys=True, key_cache_ttl_s=3600))
        # The bucket is still taken on every request (its cost is part of the figure), but never
        # empties: the bench sends far more than a key's real rate.
        keyed_app.state.access.limiter.limits = dict.fromkeys(keys.Role, keys.RateLimit(1e9, 1e9))
        path = f"/v1/bridges/{bridge_id}"
        auth = {"Authorization": f"Bearer {token}"}

        async def run() -> dict[str, list[float]]:
            results = await time_alternating(
                {"open": (open_app, {}), "keyed": (keyed_app, auth)}, path, args.requests
            )
            keyed_app.state.access.cache.clear()
            results["first request of a key (cache miss)"] = await time_requests(keyed_app, path, auth, 1)
            results["wrong key (401)"] = await time_requests(
                keyed_app, path, {"Authorization": "Bearer shm_00000000_x"}, 200
            )
            return results

        results = asyncio.run(run())
        load = os.getloadavg()[0]
        backend = "PostgreSQL" if args.postgres else "SQLite"
        print(
            f"\nGET {path}, in-process ASGI, {backend}, {args.requests} requests each, 1-minute load {load:.1f}"
        )
        print(f"{'what':<40}{'median ms':>11}{'p95 ms':>9}")
        for name, samples in results.items():
            p95 = statistics.quantiles(samples, n=20)[-1] if len(samples) >= 20 else max(samples)
            print(f"{name:<40}{statistics.median(samples):>11.3f}{p95:>9.3f}")
        added = statistics.median(results["keyed"]) - statistics.median(results["open"])
        verdict = "met" if added < TARGET_MS else "NOT met"
        print(f"authentication adds {added:.3f} ms per request (median); target < {TARGET_MS} ms: {verdict}")
    finally:
        for name in scratches:
            drop_database(name)


if __name__ == "__main__":
    main()
