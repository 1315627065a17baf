"""Scratch PostgreSQL databases for the benchmarks: created, migrated, dropped."""

from __future__ import annotations

import os
import uuid

from sqlalchemy import create_engine, text

from app.db.migrate import upgrade_to_head

ADMIN_URL = os.environ.get("SHM_BENCH_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def create_database(prefix: str = "shm_bench", *, migrate: bool = True) -> tuple[str, str]:
    """A fresh database, migrated to this tree's head unless told not to: (name, url).
    Raises when PostgreSQL does not answer."""
    name = f"{prefix}_{uuid.uuid4().hex[:8]}"
    admin = create_engine(ADMIN_URL, isolation_level="AUTOCOMMIT", connect_args={"connect_timeout": 3})
    try:
        with admin.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
    finally:
        admin.dispose()
    url = ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    if migrate:
        upgrade_to_head(url)
    return name, url


def drop_database(name: str) -> None:
    admin = create_engine(ADMIN_URL, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        admin.dispose()
