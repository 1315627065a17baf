"""No foreign key from ``passage_dafs.sensor_id`` or ``window_accumulators.sensor_id`` to ``sensors``.

The worker writes a batch's DAF rows and accumulator cells (25 passages of 15 sensors: 375 of
each) in one statement each, and PostgreSQL checks a foreign key by one query per inserted row:
the four keys of those two tables cost the worker 0.4-0.5 ms of PostgreSQL CPU a passage, 15-20 %
of its CPU (bench/bench_worker.py with the keys dropped against kept). The two on ``sensor_id``
guard nothing another rule does not: sensors are never deleted (only with their bridge, whose
delete reaches both tables through their ``passage_id`` and ``bridge_id`` keys, kept), and the
worker takes every sensor id from the bridge's own sensor rows. Those two keys go; the cascades stay.

Revision ID: 0015
Revises: 0014
Create Date: 2026-12-22 06:10:00
"""

from __future__ import annotations

from alembic import op

revision = "0015"
down_revision = "0014"
branch_labels = None
depends_on = None

_TABLES = ("passage_dafs", "window_accumulators")


def upgrade() -> None:
    for table in _TABLES:
        with op.batch_alter_table(table) as batch:
            batch.drop_constraint(f"fk_{table}_sensor_id_sensors", type_="foreignkey")


def downgrade() -> None:
    for table in _TABLES:
        with op.batch_alter_table(table) as batch:
            batch.create_foreign_key(
                f"fk_{table}_sensor_id_sensors", "sensors", ["sensor_id"], ["id"], ondelete="CASCADE"
            )
