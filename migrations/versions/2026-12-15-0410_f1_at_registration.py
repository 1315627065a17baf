"""f1 may be omitted at registration: the bridge estimates it from its first passages.

``bridges.f1_hz`` becomes nullable (null while the estimate is not yet stable) and says
where it comes from (``f1_source``: registered, estimated, estimating) and since when
(``f1_since``), with the fixed estimate's standard error and passage count. Passages get
the status ``awaiting_f1``: f1 measured, DAF waiting for the bridge's f1. Existing bridges
are ``registered`` since their registration.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-15 04:10:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None

_F1_SOURCE_CHECK = (
    "(f1_source = 'estimating' AND f1_hz IS NULL AND f1_since IS NULL)"
    " OR (f1_source IN ('registered', 'estimated') AND f1_hz IS NOT NULL AND f1_since IS NOT NULL)"
)
_STATUSES_BEFORE = "status IN ('queued', 'processing', 'processed', 'rejected')"
_STATUSES_AFTER = "status IN ('queued', 'processing', 'processed', 'rejected', 'awaiting_f1')"


def upgrade() -> None:
    with op.batch_alter_table("bridges") as batch:
        batch.alter_column("f1_hz", existing_type=sa.Float(), nullable=True)
        batch.add_column(sa.Column("f1_source", sa.String(16), nullable=False, server_default="registered"))
        batch.add_column(sa.Column("f1_since", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("f1_estimate_standard_error_hz", sa.Float(), nullable=True))
        batch.add_column(sa.Column("f1_estimate_count", sa.Integer(), nullable=True))
    op.execute("UPDATE bridges SET f1_since = created_at")
    with op.batch_alter_table("bridges") as batch:
        batch.create_check_constraint(op.f("ck_bridges_f1_source_consistent"), _F1_SOURCE_CHECK)
    with op.batch_alter_table("passages") as batch:
        batch.drop_constraint(op.f("ck_passages_known_status"), type_="check")
        batch.create_check_constraint(op.f("ck_passages_known_status"), _STATUSES_AFTER)


def downgrade() -> None:
    # Passages waiting for an f1 go back to the queue, and a bridge without one cannot be
    # represented before this revision: refuse rather than invent an f1.
    op.execute("UPDATE passages SET status = 'queued' WHERE status = 'awaiting_f1'")
    with op.batch_alter_table("passages") as batch:
        batch.drop_constraint(op.f("ck_passages_known_status"), type_="check")
        batch.create_check_constraint(op.f("ck_passages_known_status"), _STATUSES_BEFORE)
    bind = op.get_bind()
    if bind.execute(sa.text("SELECT count(*) FROM bridges WHERE f1_hz IS NULL")).scalar():
        raise RuntimeError(
            "bridges still estimating their f1 exist; register an f1 (shm reprocess --f1-hz) first"
        )
    with op.batch_alter_table("bridges") as batch:
        batch.drop_constraint(op.f("ck_bridges_f1_source_consistent"), type_="check")
        batch.drop_column("f1_estimate_count")
        batch.drop_column("f1_estimate_standard_error_hz")
        batch.drop_column("f1_since")
        batch.drop_column("f1_source")
        batch.alter_column("f1_hz", existing_type=sa.Float(), nullable=False)
