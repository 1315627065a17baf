"""The damage score's third healthy cumulant per baseline (``baselines.score_third_cumulant``).

The score reads a window's ``Q`` with three cumulants measured on the baseline's pseudo-windows
(``app.analysis.damage_score``): with two, the far tail the one-a-year threshold sits in was too
light and the false-alarm rate about 1.8 a year for the stated 1. Null on baselines calibrated
before: their windows keep the two-cumulant reading until the baseline is recalibrated.

Revision ID: 0014
Revises: 0013
Create Date: 2026-12-15 07:15:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0014"
down_revision = "0013"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("baselines") as batch:
        batch.add_column(sa.Column("score_third_cumulant", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("baselines") as batch:
        batch.drop_column("score_third_cumulant")
