"""Service settings: every knob is an environment variable prefixed ``SHM_``.

Built once by :func:`get_settings` (cached) and never at import time, so tests and
commands can set the environment first and then ask for the settings.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.analysis.damage_index import DEFAULT_MIN_DYNAMIC_INCREMENT, DEFAULT_MIN_PASSAGES_PER_BIN

MIB = 1024 * 1024
#: How long a SQLite writer waits for the lock; the engine's default too.
SQLITE_BUSY_TIMEOUT_MS = 30_000


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="SHM_", extra="ignore")

    database_url: str = Field(
        default=f"sqlite:///{Path('var/shm.sqlite3').as_posix()}",
        description="SQLAlchemy URL; SQLite file by default, postgresql+psycopg://... in production.",
    )
    sqlite_busy_timeout_ms: int = Field(
        default=SQLITE_BUSY_TIMEOUT_MS,
        ge=0,
        description="How long a SQLite writer waits for the lock before a 503.",
    )
    log_level: str = "INFO"
    log_json: bool = Field(default=True, description="One JSON object per log line.")
    log_file: str | None = Field(default=None, description="Append logs to this file instead of stderr.")

    # Ingestion limits: stated in the README and in every 413/422 that enforces them.
    max_body_bytes: int = Field(default=16 * MIB, gt=0)
    max_batch_body_bytes: int = Field(
        default=64 * MIB,
        gt=0,
        description="100 passages of 15 x 2,000 samples are about 40 MiB of JSON; parsing takes ~7x the body in memory.",
    )
    max_batch_items: int = Field(default=100, gt=0, le=1000)
    max_samples_per_trace: int = Field(default=65_536, gt=0)
    max_values_per_passage: int = Field(
        default=1_048_576,
        gt=0,
        description="JSON values in one passage body (samples of all traces), counted on the raw bytes "
        "before parsing: a parsed value costs about 32 bytes.",
    )
    max_values_per_batch: int = Field(default=4_194_304, gt=0, description="The same for a batch body.")
    ingest_on_event_loop_max_samples: int = Field(
        default=131_072,
        ge=0,
        description="On PostgreSQL, a single passage of at most this many samples in all (15 x 2,000 is "
        "30,000) is validated and encoded on the server's event loop, its insert awaited there, "
        "instead of a worker thread: the thread hop and the GIL hand-offs around it cost more CPU "
        "than the work (README 'Limits and timeouts'). The loop answers nothing else while it "
        "checks and encodes a passage (a few ms). 0: always a worker thread.",
    )

    # Concurrency and timeouts (README "Limits and timeouts").
    max_concurrent_requests: int | None = Field(
        default=None,
        gt=0,
        le=1000,
        description="Requests inside the application at once (default 16 on PostgreSQL, 4 on SQLite, "
        "whose single write lock the embedded worker shares); the connection pool and the thread pool "
        "are sized from it.",
    )
    max_waiting_requests: int = Field(default=256, ge=0, description="Requests queued for a slot.")
    queue_wait_s: float = Field(default=2.0, ge=0, description="Longest wait for a slot, then 503.")
    overload_retry_after_s: int = Field(default=1, gt=0)
    keep_alive_timeout_s: int = Field(default=5, gt=0, description="Idle keep-alive connection closed after.")
    header_timeout_s: float = Field(default=10.0, gt=0, description="A request head must arrive within.")
    body_timeout_s: float = Field(default=60.0, gt=0, description="A request body must arrive within.")
    max_connections: int = Field(
        default=1000, gt=0, description="Open connections (uvicorn limit_concurrency; 503 beyond)."
    )

    # Worker.
    worker_batch_size: int = Field(default=25, gt=0, le=500)
    worker_max_batch_size: int = Field(
        default=100,
        gt=0,
        le=500,
        description="While the queue stays deep (each claim came back full), a worker doubles its "
        "claim up to this many passages: the round trips of a batch are per batch, not per passage, "
        "so under load, when every round trip waits for a core, a larger batch keeps the rate up. "
        "Below worker_batch_size it is worker_batch_size.",
    )
    embedded_api_nice: int = Field(
        default=10,
        ge=0,
        le=19,
        description="With the embedded worker (`shm serve` without --no-worker), the API process "
        "lowers its own CPU priority by this much after starting the worker, so that under a load "
        "that takes every core the worker keeps processing (0: both at the same priority).",
    )
    worker_poll_interval_s: float = Field(default=0.5, gt=0)
    worker_lease_s: float = Field(
        default=60.0,
        gt=0,
        description="A claimed passage whose worker died is claimable again after this long.",
    )
    worker_max_attempts: int = Field(default=3, gt=0)
    include_multiple_presence: bool = Field(
        default=False,
        description="Count passages flagged multiple_presence in windows and baselines.",
    )

    # Access.
    require_api_keys: bool = Field(
        default=False,
        description="Refuse unauthenticated calls even while no key exists (otherwise: open until the first key).",
    )
    key_cache_ttl_s: float = Field(
        default=10.0, ge=0, description="A revoked key stops working within this long in each API process."
    )

    # Damage index defaults for new bridges.
    default_min_passages_per_bin: int = Field(default=DEFAULT_MIN_PASSAGES_PER_BIN, gt=0)
    default_min_dynamic_increment: float = Field(default=DEFAULT_MIN_DYNAMIC_INCREMENT, ge=0)

    # Alerting and webhooks (app/alerts).
    webhook_allow_loopback: bool = Field(
        default=False,
        description="Let webhook URLs resolve to loopback addresses (the demo and tests; never in production).",
    )
    webhook_allow_private: bool = Field(
        default=False, description="Let webhook URLs resolve to private (RFC 1918, ULA) addresses."
    )
    webhook_timeout_s: float = Field(default=5.0, gt=0, le=60, description="Per attempt, connect and read.")
    webhook_poll_interval_s: float = Field(default=0.25, gt=0, description="Delivery loop's outbox poll.")
    webhook_lease_s: float = Field(
        default=30.0, gt=0, description="A claimed delivery whose sender died is sent again after this long."
    )
    webhook_retry_base_s: float = Field(default=10.0, gt=0, description="First retry delay; doubles.")
    webhook_retry_max_delay_s: float = Field(default=4 * 3600.0, gt=0)
    webhook_retry_budget_s: float = Field(
        default=24 * 3600.0, gt=0, description="After this long an undelivered event is given up."
    )
    webhook_secret_overlap_s: float = Field(
        default=24 * 3600.0, ge=0, description="How long the previous secret still signs after a rotation."
    )
    alert_tick_interval_s: float = Field(default=30.0, gt=0, description="How often no_data is checked.")


#: Default concurrency limits: SQLite has one write lock, shared with the embedded worker.
DEFAULT_CONCURRENCY_POSTGRESQL = 16
DEFAULT_CONCURRENCY_SQLITE = 4


def concurrency_limit(settings: Settings, *, embedded_worker: bool = False) -> int:
    """``max_concurrent_requests``, or the default for the database (and the embedded worker).

    With the embedded worker on PostgreSQL the default is at most 2 per core + 2 (6 on 2 cores):
    every request in the application may keep a PostgreSQL backend busy, and backends run at
    the worker's priority whatever the API's, so more requests than the cores can serve only
    take the cores from the worker (measured under 200 clients on 2 cores: with 16 the worker
    kept 317 passages/s, with 6 507/s, while the requests answered fell by 6 %).
    """
    if settings.max_concurrent_requests is not None:
        return settings.max_concurrent_requests
    if settings.database_url.startswith("sqlite"):
        return DEFAULT_CONCURRENCY_SQLITE
    if embedded_worker:
        return min(DEFAULT_CONCURRENCY_POSTGRESQL, 2 * usable_cores() + 2)
    return DEFAULT_CONCURRENCY_POSTGRESQL


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
