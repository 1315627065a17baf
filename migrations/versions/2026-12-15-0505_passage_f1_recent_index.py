"""A partial index for a bridge's latest passages with an f1 (``GET /v1/bridges/{id}``).

Without it the measured-f1 query scans every passage of a bridge none of whose records has a
free-vibration tail, on every read of the bridge.

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-15 04:10:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0013"
down_revision = "0012"
branch_labels = None
depends_on = None


def upgrade() -> None:
    where = sa.text("f1_hz IS NOT NULL")
    op.create_index(
        "ix_passages_bridge_f1_recent",
        "passages",
        ["bridge_id", "measured_at", "id"],
        postgresql_where=where,
        sqlite_where=where,
    )


def downgrade() -> None:
    op.drop_index("ix_passages_bridge_f1_recent", table_name="passages")
