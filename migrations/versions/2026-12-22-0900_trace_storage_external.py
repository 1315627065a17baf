"""``passage_traces.strain_encoded`` stored out of line without PostgreSQL's own compression.

The column holds traces zstd-compressed by the service (``q-delta-zstd-v1``), about 30 KB a
passage, which PostgreSQL's TOAST tried to compress again with pglz on every insert before
storing them out of line uncompressed, as pglz gains nothing on zstd output. Without that
attempt PostgreSQL's CPU per ingested passage is 0.72x (JSON) and 0.52x (f32le-base64) what it
was (`bench/bench_ingest.py --baseline-rev 0deaea0`, PostgreSQL backends' rows). ``EXTERNAL`` stores the value out of line as
it is: the same bytes on disk, no attempt. It applies to rows written from now on; existing rows
keep their storage, and read the same. SQLite has no such setting: nothing to do there.

Revision ID: 0016
Revises: 0015
Create Date: 2026-12-22 09:00:00
"""

from __future__ import annotations

from alembic import op

revision = "0016"
down_revision = "0015"
branch_labels = None
depends_on = None


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("ALTER TABLE passage_traces ALTER COLUMN strain_encoded SET STORAGE EXTERNAL")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("ALTER TABLE passage_traces ALTER COLUMN strain_encoded SET STORAGE EXTENDED")
