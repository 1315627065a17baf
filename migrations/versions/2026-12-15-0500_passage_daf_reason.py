"""Why a processed passage's sensors have no DAF: ``passages.daf_reason``.

Nullable: passages processed before this revision keep no reason until they are processed
again (``shm reprocess``).

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-15 04:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("passages") as batch:
        batch.add_column(sa.Column("daf_reason", sa.String(500), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("passages") as batch:
        batch.drop_column("daf_reason")
