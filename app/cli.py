"""``shm``: run the service, the worker, migrations and re-processing."""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from app.config import Settings, get_settings
from app.logs import configure_logging

logger = logging.getLogger("shm")

ENVIRONMENT = """\
environment (every setting is an SHM_* variable; see app/config.py):
  SHM_DATABASE_URL        SQLAlchemy URL (default sqlite:///var/shm.sqlite3;
                          PostgreSQL: postgresql+psycopg://user:password@host:5432/db)
  SHM_LOG_LEVEL           DEBUG, INFO (default), WARNING, ...
  SHM_LOG_JSON            one JSON object per log line (default true; `shm demo` writes
                          its logs to var/shm.log unless SHM_LOG_JSON=true is set)
  SHM_WORKER_BATCH_SIZE   passages a worker claims at a time (default 25)
  SHM_SQLITE_BUSY_TIMEOUT_MS  how long a SQLite writer waits for the lock (default 30000)
"""


def _migrate(settings: Settings) -> None:
    from app.db.migrate import upgrade_to_head

    upgrade_to_head(settings.database_url)


def cmd_migrate(args: argparse.Namespace, settings: Settings) -> int:
    _migrate(settings)
    print(f"database at the newest migration: {settings.database_url.split('@')[-1]}")
    return 0


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _exposed_without_keys(settings: Settings, host: str) -> bool:
    """Whether serving on `host` would expose an open service (no usable key) beyond this machine."""
    if _is_loopback(host) or settings.require_api_keys:
        return False
    from app.clock import utc_now
    from app.db.engine import build_engine, session_factory, unit_of_work
    from app.services.keys import any_usable_key

    engine = build_engine(settings.database_url, sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms)
    try:
        with unit_of_work(session_factory(engine), read_only=True) as session:
            return not any_usable_key(session, utc_now())
    finally:
        engine.dispose()


def cmd_serve(args: argparse.Namespace, settings: Settings) -> int:
    import uvicorn

    from app.api.server import reuse_port_socket, uvicorn_options
    from app.main import create_app

    if not args.no_migrate:
        _migrate(settings)
    if not args.open and _exposed_without_keys(settings, args.host):
        print(
            f"shm serve: no API key exists, so the service would be open to anyone reaching {args.host}; "
            "create one with 'shm keys create --role admin --name <you>', or pass --open to run open",
            file=sys.stderr,
        )
        return 2
    app = create_app(settings, run_worker=not args.no_worker)
    sockets = None
    if args.reuse_port:
        try:
            sockets = [reuse_port_socket(args.host, args.port)]
        except OSError as exc:
            print(
                f"shm serve: cannot listen on {args.host}:{args.port} with SO_REUSEPORT: {exc}",
                file=sys.stderr,
            )
            return 2
    # Keep-alive, header and connection limits (README "Limits and timeouts").
    server = uvicorn.Server(uvicorn.Config(app, host=args.host, port=args.port, **uvicorn_options(settings)))
    with contextlib.suppress(KeyboardInterrupt):  # as uvicorn.run: a second Ctrl-C during shutdown
        server.run(sockets=sockets)
    if not server.started:
        return STARTUP_FAILURE_EXIT_CODE  # as uvicorn.run: the app or the socket failed to start
    return 0


def cmd_worker(args: argparse.Namespace, settings: Settings) -> int:
    from app.db.engine import build_engine, session_factory
    from app.worker.loop import Worker

    engine = build_engine(settings.database_url, sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms)
    worker = Worker(session_factory(engine), settings)
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        if stop.is_set():
            logger.warning("second signal: exiting now")
            sys.exit(1)
        logger.info("signal received: finishing the batch in hand, then stopping")
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if args.once:
        processed = worker.drain(stop=stop)
        print(f"processed {processed} passage(s)")
    else:
        from app.alerts.delivery import start_delivery_thread

        delivery_thread, delivery_stop = start_delivery_thread(worker.factory, settings)
        worker.run_forever(stop, heartbeat_file=Path(args.heartbeat_file) if args.heartbeat_file else None)
        delivery_stop.set()
        delivery_thread.join(timeout=2 * settings.webhook_timeout_s)
    engine.dispose()
    return 0


def heartbeat_age_s(path: Path, now_s: float | None = None) -> float | None:
    """Seconds since `path` was last modified (touched), or None if it does not exist."""
    import time

    try:
        modified_s = path.stat().st_mtime
    except FileNotFoundError:
        return None
    return (time.time() if now_s is None else now_s) - modified_s


def cmd_check_heartbeat(args: argparse.Namespace, settings: Settings) -> int:
    """0 when the heartbeat file is younger than --max-age-s, else 1 (a container health check)."""
    age_s = heartbeat_age_s(Path(args.path))
    if age_s is None:
        print(f"unhealthy: no heartbeat file {args.path}", file=sys.stderr)
        return 1
    if age_s > args.max_age_s:
        print(f"unhealthy: last heartbeat {age_s:.0f} s ago (limit {args.max_age_s:g} s)", file=sys.stderr)
        return 1
    return 0


def cmd_reprocess(args: argparse.Namespace, settings: Settings) -> int:
    from app.db.engine import build_engine, session_factory
    from app.errors import ProblemError
    from app.worker.reprocess import reprocess_bridge

    engine = build_engine(settings.database_url, sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms)
    try:
        report = reprocess_bridge(
            session_factory(engine), settings, args.bridge, f1_hz=args.f1_hz, progress=not args.quiet
        )
    except ProblemError as exc:
        print(f"shm reprocess: {exc.detail}", file=sys.stderr)
        return 2
    finally:
        engine.dispose()
    print(report.summary())
    return 0 if report.ok else 1


def _write_secret(path: str, token: str) -> None:
    """Write a key to a file only its owner can read (created that way, never widened later)."""
    import os

    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as handle:
        handle.write(token + "\n")


def cmd_keys(args: argparse.Namespace, settings: Settings) -> int:
    """Create, list or revoke API keys straight in the database (the first admin key)."""
    from datetime import timedelta

    from app.clock import utc_now
    from app.db.engine import build_engine, session_factory, unit_of_work
    from app.errors import ProblemError
    from app.services import keys

    engine = build_engine(settings.database_url, sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms)
    now = utc_now()
    try:
        with unit_of_work(session_factory(engine)) as session:
            if args.keys_command == "create" and args.if_none and keys.any_usable_key(session, now):
                print("a usable key exists already; none created (--if-none)")
            elif args.keys_command == "create":
                key, token = keys.create_key(
                    session,
                    name=args.name,
                    role=keys.Role(args.role),
                    bridge_ids=args.bridge or None,
                    can_manage_baselines=args.baselines,
                    expires_at=now + timedelta(days=args.expires_in_days) if args.expires_in_days else None,
                    now=now,
                )
                if args.output:
                    _write_secret(args.output, token)
                    print(f"created key {key.id} ({key.prefix}, {key.role}); written to {args.output}")
                else:
                    print(f"created key {key.id} ({key.prefix}, {key.role}); it is shown this once:")
                    print(token)
            elif args.keys_command == "list":
                for key in keys.list_keys(session, None, 10_000):
                    scope = "all bridges" if key.bridge_ids is None else f"bridges {key.bridge_ids}"
                    state = "revoked" if key.revoked_at else "active"
                    print(f"{key.id:>4}  {key.prefix}  {key.role:<8}  {state:<7}  {scope}  {key.name}")
            else:
                key = keys.revoke_key(session, args.key_id, now)
                print(f"revoked key {key.id} ({key.prefix})")
    except ProblemError as exc:
        print(f"shm keys: {exc.detail}", file=sys.stderr)
        return 2
    finally:
        engine.dispose()
    return 0


def cmd_demo(args: argparse.Namespace, settings: Settings) -> int:
    from app.demo import run_demo

    return run_demo(
        settings,
        host=args.host,
        port=args.port,
        rate_hz=args.rate,
        window_s=args.window_s,
        reset=args.reset,
        max_windows=args.max_windows,
    )


def _database_problem(exc: BaseException) -> str | None:
    """One line for a database that is missing, unreachable or refuses us; None for other errors."""
    from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError

    if isinstance(exc, DBAPIError):
        original = str(exc.orig).strip().splitlines()
        return original[0] if original else type(exc.orig).__name__
    if isinstance(exc, ArgumentError | NoSuchModuleError):
        return f"SHM_DATABASE_URL is not a usable SQLAlchemy URL ({exc})"
    return None


def _database_label(url: str) -> str:
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return "(unparsable URL)"


#: uvicorn's exit status when the server did not start (`uvicorn.run` exits with it too).
STARTUP_FAILURE_EXIT_CODE = 3

#: The demo's defaults: 4 passages/s and 60 s windows (the shortest a bridge may have) close a
#: window every minute with about 240 passages in it (about 20 per speed bin over 15-18 m/s).
DEMO_RATE_HZ = 4.0
DEMO_WINDOW_S = 60


def _window_s(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number of seconds, got {text!r}") from None
    if value < 60:
        raise argparse.ArgumentTypeError(f"a bridge's DI window is at least 60 s, got {value}")
    return value


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown after each option that has one; descriptions and epilogs kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default in (None, False) or isinstance(action, argparse._HelpAction):
            return action.help
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    common: dict = {"formatter_class": _HelpFormatter, "epilog": ENVIRONMENT}
    parser = argparse.ArgumentParser(prog="shm", description=__doc__, **common)
    sub = parser.add_subparsers(dest="command", required=True)

    serve = sub.add_parser(
        "serve",
        help="run the HTTP API and dashboard (with an in-process worker by default)",
        description="Serve the API, the dashboard (/) and the API docs (/docs, /redoc).",
        **common,
    )
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on")
    serve.add_argument("--port", type=int, default=8000, help="port to listen on")
    serve.add_argument("--no-worker", action="store_true", help="API only; run `shm worker` apart")
    serve.add_argument("--no-migrate", action="store_true", help="do not migrate the database first")
    serve.add_argument(
        "--open", action="store_true", help="serve a non-loopback address even while no API key exists"
    )
    serve.add_argument(
        "--reuse-port",
        action="store_true",
        help="listen with SO_REUSEPORT (Linux): several `shm serve --no-worker --reuse-port` on one "
        "port share its connections, spread by the kernel (run `shm migrate` once first and give "
        "them --no-migrate)",
    )
    serve.set_defaults(func=cmd_serve)

    worker = sub.add_parser("worker", help="process queued passages until stopped", **common)
    worker.add_argument("--once", action="store_true", help="drain the queue, then exit")
    worker.add_argument(
        "--heartbeat-file",
        metavar="PATH",
        help="touch this file after every loop iteration (read by `shm check-heartbeat`)",
    )
    worker.set_defaults(func=cmd_worker)

    beat = sub.add_parser(
        "check-heartbeat",
        help="exit 0 if a heartbeat file was touched recently (a container health check)",
        **common,
    )
    beat.add_argument("path", help="the file given to --heartbeat-file")
    beat.add_argument("--max-age-s", type=float, default=60.0, help="oldest healthy heartbeat, s")
    beat.set_defaults(func=cmd_check_heartbeat)

    migrate = sub.add_parser("migrate", help="bring the database schema to the newest migration", **common)
    migrate.set_defaults(func=cmd_migrate)

    reprocess = sub.add_parser(
        "reprocess", help="rebuild all derived data of a bridge from raw traces", **common
    )
    reprocess.add_argument("--bridge", type=int, required=True, help="bridge id")
    reprocess.add_argument("--f1-hz", type=float, default=None, help="set a new first frequency, Hz, first")
    reprocess.add_argument("--quiet", action="store_true", help="no progress on stderr")
    reprocess.set_defaults(func=cmd_reprocess)

    keys = sub.add_parser("keys", help="create, list or revoke API keys (the first admin key, too)", **common)
    keys_sub = keys.add_subparsers(dest="keys_command", required=True)
    create = keys_sub.add_parser("create", help="a new key; its secret is printed once")
    create.add_argument("--role", choices=["admin", "operator", "vendor"], required=True)
    create.add_argument("--name", required=True, help="who or what holds it")
    create.add_argument(
        "--bridge",
        type=int,
        action="append",
        default=[],
        help="a bridge in scope (repeat; admin: all if none)",
    )
    create.add_argument("--baselines", action="store_true", help="operator: may build and activate baselines")
    create.add_argument("--expires-in-days", type=float, default=None, help="default: never expires")
    create.add_argument("--output", help="write the key to this file (mode 600) instead of printing it")
    create.add_argument(
        "--if-none", action="store_true", help="create only while no usable key exists (one-shot bootstrap)"
    )
    keys_sub.add_parser("list", help="every key: id, prefix, role, state, scope")
    revoke = keys_sub.add_parser("revoke", help="revoke a key at once")
    revoke.add_argument("key_id", type=int)
    keys.set_defaults(func=cmd_keys)

    demo = sub.add_parser(
        "demo",
        help="SQLite service + worker + dashboard + a simulated bridge feeding it",
        description="The whole product on one machine: healthy traffic, a baseline built from it, "
        "more healthy traffic, then traffic over a 30 % full-through crack. One console line per "
        "phase and per closed DI window; the service's logs go to var/shm.log.",
        **common,
    )
    demo.add_argument("--host", default="127.0.0.1", help="address to listen on")
    demo.add_argument("--port", type=int, default=8000, help="port of the API and the dashboard")
    demo.add_argument("--rate", type=float, default=DEMO_RATE_HZ, help="simulated passages per second")
    demo.add_argument(
        "--window-s", type=_window_s, default=DEMO_WINDOW_S, help="DI window of the demo bridge, s (>= 60)"
    )
    demo.add_argument(
        "--reset",
        action="store_true",
        help="start from an empty database (deletes the SQLite file); without it a re-run reuses the data",
    )
    demo.add_argument(
        "--max-windows",
        type=int,
        default=0,
        help="stop after this many closed windows over the crack (0: run until Ctrl-C)",
    )
    demo.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    settings = get_settings()
    configure_logging(settings.log_level, settings.log_json, settings.log_file)
    try:
        return int(args.func(args, settings) or 0)
    except Exception as exc:
        problem = _database_problem(exc)
        if problem is None:
            raise
        print(
            f"shm {args.command}: database {_database_label(settings.database_url)}: {problem}",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
