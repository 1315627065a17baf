"""Temperature-binned damage score: the bridge's bin width and the width a calibration used.

``bridges.temperature_bin_width_c`` (null: off, the default) splits the score's (sensor,
velocity bin) cells by the passages' deck temperature (``app.analysis.temperature_bins``);
``baselines.score_temperature_bin_width_c`` records the width a baseline's score calibration was
measured with (null: velocity cells and the sensors' pooled sd, as before). Existing rows keep
null: nothing changes for them.

Revision ID: 0018
Revises: 0017
Create Date: 2026-12-22 16:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0018"
down_revision = "0017"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("bridges") as batch:
        batch.add_column(sa.Column("temperature_bin_width_c", sa.Float(), nullable=True))
        batch.create_check_constraint(
            "positive_temperature_bin_width", "temperature_bin_width_c IS NULL OR temperature_bin_width_c > 0"
        )
    with op.batch_alter_table("baselines") as batch:
        batch.add_column(sa.Column("score_temperature_bin_width_c", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("baselines") as batch:
        batch.drop_column("score_temperature_bin_width_c")
    with op.batch_alter_table("bridges") as batch:
        batch.drop_constraint("positive_temperature_bin_width", type_="check")
        batch.drop_column("temperature_bin_width_c")
