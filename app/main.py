"""The FastAPI application factory."""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import os
import signal
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any, cast

import anyio.to_thread
from fastapi import Depends, FastAPI
from sqlalchemy.engine import Engine

from app.api.access import AccessControl, AuditMiddleware, authorize, check_every_route_declared
from app.api.body_limit import BodyLimitMiddleware
from app.api.concurrency import ConcurrencyLimiter, ConcurrencyLimitMiddleware
from app.api.openapi import install_problem_openapi
from app.api.problems import install_problem_handlers
from app.api.timeouts import BodyTimeoutMiddleware
from app.config import Settings, concurrency_limit, get_settings
from app.db.engine import POOL_TIMEOUT_S, build_engine, session_factory
from app.services.ingestion import AsyncPassageWriter, can_insert_without_session

#: Pooled connections beyond the concurrency limit: the probes (exempt from the limit) and a
#: route that would hold a second connection.
POOL_HEADROOM = 4
#: Threads beyond the concurrency limit: the probes, and FastAPI's thread hops that run
#: outside a request's own work (a dependency's exit), so a request in the application
#: always finds a thread.
THREAD_HEADROOM = 8
#: The embedded worker's own pool: it never competes with requests for a connection.
WORKER_POOL_SIZE = 2
#: How long shutdown waits for the embedded worker's batch in hand, s.
WORKER_STOP_TIMEOUT_S = 60.0


def run_embedded_worker(settings: Settings, stop: Any, parent_pid: int) -> None:
    """The embedded worker, in a child process: its own interpreter, engine and connections.

    A thread in the server's process shared the GIL with the request threads: under 200
    clients it ran at a fifth of its idle rate. As a process, the OS shares the cores between it
    and the API. It stops when `stop` is set (the server's shutdown), on SIGTERM, or when the
    server process is gone; Ctrl-C reaches the whole process group, so SIGINT is left to the
    server, which then sets `stop` and lets the batch in hand finish.
    """
    from app.logs import configure_logging
    from app.worker.loop import Worker

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda _signum, _frame: stop.set())
    configure_logging(settings.log_level, settings.log_json, settings.log_file)

    def watch_parent() -> None:
        while not stop.wait(1.0):
            if os.getppid() != parent_pid:
                stop.set()

    threading.Thread(target=watch_parent, name="shm-worker-parent-watch", daemon=True).start()
    engine = build_engine(
        settings.database_url,
        sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms,
        pool_size=WORKER_POOL_SIZE,
    )
    try:
        Worker(session_factory(engine), settings).run_forever(cast(threading.Event, stop))
    finally:
        engine.dispose()


def freeze_startup_objects() -> bool:
    """Take the objects alive now out of the cyclic garbage collector, once per process;
    whether this call did.

    A started app holds about 200,000 objects the collector tracks (routes, models, the OpenAPI
    schema, SQLAlchemy's mappers, imported modules), alive as long as the process. A full
    collection traversed them all: 90 ms of CPU (`bench/bench_gc.py`), during which the event
    loop answers nothing; the collector starts one by itself whenever the objects that survived
    its younger generations reach a quarter of the old ones. ``gc.freeze`` moves them to a permanent generation the collector
    skips (the standard library's remedy for this case); a collection first frees what start-up
    left as garbage. Objects reachable only from frozen ones in a cycle are never freed, hence
    once per process: the first app's start-up objects, not those of later apps in one process
    (tests).
    """
    if gc.get_freeze_count():
        return False
    gc.collect()
    gc.freeze()
    return True


def lower_own_priority(increment: int) -> int:
    """Raise this process's nice value by `increment` (all its threads); return the new value.

    The embedded worker is a child process at the server's original priority; lowered, the API
    process yields the cores to it when both want them, and takes them all when the worker
    idles. Linux sets a nice value per thread (``setpriority(PRIO_PROCESS, tid)``) and a new
    thread inherits its creator's, so every existing thread is lowered and later ones follow.
    Raising the worker instead would need privileges; lowering one's own never does.
    """
    if increment <= 0:
        return os.getpriority(os.PRIO_PROCESS, 0)
    tasks = Path("/proc/self/task")
    if not tasks.is_dir():  # not Linux: the whole process at once
        return os.nice(increment)
    for tid in (int(t.name) for t in tasks.iterdir()):
        with contextlib.suppress(OSError):  # a thread that has just ended
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + increment))
    return os.getpriority(os.PRIO_PROCESS, 0)


#: Connections of the event loop's passage writer: each insert holds one for a round trip of about
#: a millisecond, so a few serve hundreds of passages a second.
EVENT_LOOP_WRITER_CONNECTIONS = 4


def event_loop_writer(settings: Settings, engine: Engine) -> AsyncPassageWriter | None:
    """The writer of passages stored on the event loop (PostgreSQL, unless that is turned off)."""
    if settings.ingest_on_event_loop_max_samples == 0 or not can_insert_without_session(engine):
        return None
    return AsyncPassageWriter(engine, EVENT_LOOP_WRITER_CONNECTIONS, POOL_TIMEOUT_S)


def create_app(settings: Settings | None = None, *, run_worker: bool = False) -> FastAPI:
    """The API; with ``run_worker`` a worker process runs beside it (the embedded setup)."""
    settings = settings or get_settings()
    limit = concurrency_limit(settings, embedded_worker=run_worker)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # Every request in the application may need a thread at once (and a connection,
        # see the pool size below): the default of 40 threads froze the service.
        threads = anyio.to_thread.current_default_thread_limiter()
        threads.total_tokens = max(threads.total_tokens, limit + THREAD_HEADROOM)
        worker = None
        if run_worker:
            context = multiprocessing.get_context("spawn")  # no fork of a threaded server
            stop = context.Event()
            process = context.Process(
                target=run_embedded_worker, args=(settings, stop, os.getpid()), name="shm-worker", daemon=True
            )
            process.start()
            worker = (process, stop)
            # After the start: the worker keeps the priority the server was given.
            lower_own_priority(settings.embedded_api_nice)
        # Webhooks go out wherever passages are processed (here, or in `shm worker`).
        delivery = None
        if run_worker:
            from app.alerts.delivery import start_delivery_thread

            delivery = start_delivery_thread(app.state.session_factory, settings)
        app.state.access.audit.start()
        writer = event_loop_writer(settings, app.state.engine)
        if writer is not None:
            await writer.open()
            app.state.passage_writer = writer
        freeze_startup_objects()
        try:
            yield
        finally:
            if writer is not None:
                await writer.close()
            app.state.access.audit.stop()
            if delivery is not None:
                delivery[1].set()
                delivery[0].join(timeout=2 * settings.webhook_timeout_s)
            if worker is not None:
                process, stop = worker
                stop.set()  # the batch in hand finishes; its transaction is never cut
                process.join(timeout=WORKER_STOP_TIMEOUT_S)
                if process.is_alive():  # pragma: no cover - a batch stuck past the timeout
                    process.terminate()
                    process.join(timeout=5)
            app.state.engine.dispose()

    app = FastAPI(
        title="Bridge DAF monitor",
        version="0.1.0",
        description="Truck passages in, dynamic amplification factors and damage index out.",
        lifespan=lifespan,
        dependencies=[Depends(authorize)],
        # /docs and /redoc are served by app.web from installed assets (FastAPI's load a CDN).
        docs_url=None,
        redoc_url=None,
    )
    engine = build_engine(
        settings.database_url,
        sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms,
        pool_size=limit + POOL_HEADROOM,
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.session_factory = session_factory(engine)
    app.state.access = AccessControl(
        app.state.session_factory,
        key_cache_ttl_s=settings.key_cache_ttl_s,
        force_keys=settings.require_api_keys,
    )
    limiter = ConcurrencyLimiter(
        limit,
        wait_s=settings.queue_wait_s,
        max_waiting=settings.max_waiting_requests,
        retry_after_s=settings.overload_retry_after_s,
    )
    app.state.limiter = limiter
    install_problem_handlers(app)
    # Added last = outermost: the limit, then the body's size and time.
    app.add_middleware(
        BodyLimitMiddleware,
        max_body_bytes=settings.max_body_bytes,
        max_batch_body_bytes=settings.max_batch_body_bytes,
    )
    app.add_middleware(AuditMiddleware, audit=app.state.access.audit)
    app.add_middleware(BodyTimeoutMiddleware, body_timeout_s=settings.body_timeout_s)
    app.add_middleware(ConcurrencyLimitMiddleware, limiter=limiter)
    _include_routers(app)
    install_problem_openapi(app)
    check_every_route_declared(app)
    return app


def _include_routers(app: FastAPI) -> None:
    # Each resource module exposes `router`; imported here so that a missing module
    # fails at start-up, not at the first request.
    from app.api import routers

    for router in routers():
        app.include_router(router)

    from app.web import install_web

    install_web(app)
