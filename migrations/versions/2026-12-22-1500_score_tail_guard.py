"""The damage score's guard per baseline (``baselines.score_tail_guard``).

A window's ``Q`` is divided by the guard before its tail is read (``app.analysis.damage_score``,
'The guard'): the calibration's pseudo-windows meet the baseline's own scatter, real windows the
population's, so an unguarded baseline that happened to scatter little alarms more often than
stated (``bench/study_score_tail.py``: 5 of 8 baselines over the stated rate). Null on
baselines calibrated before: their windows keep the plug-in reading (a guard of 1) until the
baseline is rebuilt or reprocessed.

Revision ID: 0017
Revises: 0016
Create Date: 2026-12-22 15:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0017"
down_revision = "0016"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("baselines") as batch:
        batch.add_column(sa.Column("score_tail_guard", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("baselines") as batch:
        batch.drop_column("score_tail_guard")
