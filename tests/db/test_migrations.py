"""The migrations are the schema: they build it, and they agree with the models."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import create_engine

from app.db.base import Base
from app.db.migrate import current_revision, head_revision


def test_migrated_database_is_at_head(database_url: str) -> None:
    engine = create_engine(database_url)
    assert current_revision(engine) == head_revision(database_url)
    engine.dispose()


def test_models_match_migrations(database_url: str) -> None:
    engine = create_engine(database_url)
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": False})
        differences = compare_metadata(context, Base.metadata)
    engine.dispose()
    assert differences == []
