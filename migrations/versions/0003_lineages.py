"""The lineages table: lineages of runs whose algorithm keeps them (scaffolding
meta-evolution), each with its born and ended generation, its origin and its JSON values
(the scaffolding coefficients).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "lineages",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("lineage_id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("born_generation", sa.Integer(), nullable=False),
        sa.Column("ended_generation", sa.Integer(), nullable=True),
        sa.Column("parent_lineage_id", sa.Integer(), nullable=True),
        sa.Column("origin", sa.String(64), nullable=False),
        sa.Column("data", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_lineages_run_id_runs"),
        sa.PrimaryKeyConstraint("run_id", "lineage_id", name="pk_lineages"),
    )


def downgrade() -> None:
    op.drop_table("lineages")
