"""The per-bridge strain pre-filter (issue 8, item 3).

``prefilter_cutoff_hz``: the cut-off of the zero-phase low-pass applied to every passage of
the bridge before the peak is taken; NULL is no filter (the paper's method), so existing
bridges keep their DAFs. ``prefilter_changed_at``: when the cut-off last changed while the
bridge already had passages, i.e. since when its stored DAFs mix cut-offs; a reprocess
clears it.

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-15 04:40:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("bridges") as batch:
        batch.add_column(sa.Column("prefilter_cutoff_hz", sa.Float(), nullable=True))
        batch.add_column(sa.Column("prefilter_changed_at", sa.DateTime(timezone=True), nullable=True))
        batch.create_check_constraint(
            op.f("ck_bridges_positive_prefilter_cutoff"),
            "prefilter_cutoff_hz IS NULL OR prefilter_cutoff_hz > 0",
        )


def downgrade() -> None:
    with op.batch_alter_table("bridges") as batch:
        batch.drop_constraint(op.f("ck_bridges_positive_prefilter_cutoff"), type_="check")
        batch.drop_column("prefilter_changed_at")
        batch.drop_column("prefilter_cutoff_hz")
