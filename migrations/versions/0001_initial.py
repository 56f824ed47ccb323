"""The first schema: experiments, runs, genomes, generations, checkpoints, failures; views.

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "experiments",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("spec", sa.Text(), nullable=False),
        sa.Column("job_file", sa.Text(), nullable=True),
        sa.Column("code_version", sa.String(length=100), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("created_at", sa.Double(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_experiments"),
        sa.UniqueConstraint("name", name="uq_experiments_name"),
    )
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("experiment_id", sa.Integer(), nullable=False),
        sa.Column("point_index", sa.Integer(), nullable=False),
        sa.Column("replicate", sa.Integer(), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("params", sa.Text(), nullable=False),
        sa.Column("point", sa.Text(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("generation", sa.Integer(), nullable=True),
        sa.Column("generations", sa.Integer(), nullable=False),
        sa.Column("lease_owner", sa.String(length=200), nullable=True),
        sa.Column("lease_expires_at", sa.Double(), nullable=True),
        sa.Column("heartbeat_at", sa.Double(), nullable=True),
        sa.Column("started_at", sa.Double(), nullable=True),
        sa.Column("finished_at", sa.Double(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", sa.Double(), nullable=False),
        sa.CheckConstraint(
            "status IN ('queued', 'running', 'interrupted', 'finished', 'failed')",
            name="ck_runs_status",
        ),
        sa.ForeignKeyConstraint(
            ["experiment_id"], ["experiments.id"], name="fk_runs_experiment_id_experiments"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_runs"),
    )
    op.create_index("ix_runs_experiment_id", "runs", ["experiment_id"])
    op.create_index("ix_runs_status", "runs", ["status"])
    op.create_table(
        "genomes",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("genome_id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("local_id", sa.BigInteger(), nullable=False),
        sa.Column("parent_id", sa.Integer(), nullable=True),
        sa.Column("lineage_id", sa.Integer(), nullable=True),
        sa.Column("birth_generation", sa.Integer(), nullable=False),
        sa.Column("operator", sa.String(length=64), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("metrics", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_genomes_run_id_runs"),
        sa.PrimaryKeyConstraint("run_id", "genome_id", name="pk_genomes"),
        sqlite_with_rowid=False,
    )
    op.create_table(
        "generations",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("generation", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("population_size", sa.Integer(), nullable=False),
        sa.Column("front_size", sa.Integer(), nullable=False),
        sa.Column("children", sa.Integer(), nullable=False),
        sa.Column("best_genome_id", sa.Integer(), nullable=False),
        sa.Column("summary", sa.Text(), nullable=False),
        sa.Column("population", sa.Text(), nullable=False),
        sa.Column("front", sa.Text(), nullable=False),
        sa.Column("recorded_at", sa.Double(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_generations_run_id_runs"),
        sa.PrimaryKeyConstraint("run_id", "generation", name="pk_generations"),
        sqlite_with_rowid=False,
    )
    op.create_table(
        "checkpoints",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("generation", sa.Integer(), nullable=False),
        sa.Column("state", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_checkpoints_run_id_runs"),
        sa.PrimaryKeyConstraint("run_id", name="pk_checkpoints"),
    )
    op.create_table(
        "evaluation_failures",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("generation", sa.Integer(), nullable=True),
        sa.Column("genome_id", sa.Integer(), nullable=True),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("worker", sa.Text(), nullable=False),
        sa.Column("error", sa.Text(), nullable=False),
        sa.Column("created_at", sa.Double(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_evaluation_failures_run_id_runs"),
        sa.PrimaryKeyConstraint("id", name="pk_evaluation_failures"),
    )
    op.create_index("ix_evaluation_failures_run_id", "evaluation_failures", ["run_id"])
    for statement in VIEWS[op.get_bind().dialect.name]:
        op.execute(statement)


# Population and front membership are JSON arrays in each generations row; these views give
# one row per member, for SQL queries: population(run_id, generation, position, genome_id,
# in_front) and fronts(run_id, generation, position, population_position, genome_id).
VIEWS = {
    "sqlite": [
        """
        CREATE VIEW population AS
        SELECT g.run_id AS run_id, g.generation AS generation,
               CAST(p.key AS INTEGER) AS position, CAST(p.value AS INTEGER) AS genome_id,
               EXISTS (SELECT 1 FROM json_each(g.front) f WHERE f.value = p.value) AS in_front
        FROM generations g, json_each(g.population) p
        """,
        """
        CREATE VIEW fronts AS
        SELECT g.run_id AS run_id, g.generation AS generation,
               CAST(f.key AS INTEGER) AS position,
               (SELECT CAST(p.key AS INTEGER) FROM json_each(g.population) p
                WHERE p.value = f.value) AS population_position,
               CAST(f.value AS INTEGER) AS genome_id
        FROM generations g, json_each(g.front) f
        """,
    ],
    "postgresql": [
        """
        CREATE VIEW population AS
        SELECT g.run_id, g.generation, (p.ord - 1)::int AS position,
               p.value::int AS genome_id,
               (g.front::jsonb @> to_jsonb(p.value::int)) AS in_front
        FROM generations g
        CROSS JOIN LATERAL jsonb_array_elements_text(g.population::jsonb)
             WITH ORDINALITY AS p(value, ord)
        """,
        """
        CREATE VIEW fronts AS
        SELECT g.run_id, g.generation, (f.ord - 1)::int AS position,
               (SELECT (p.ord - 1)::int
                FROM jsonb_array_elements_text(g.population::jsonb) WITH ORDINALITY AS p(value, ord)
                WHERE p.value = f.value LIMIT 1) AS population_position,
               f.value::int AS genome_id
        FROM generations g
        CROSS JOIN LATERAL jsonb_array_elements_text(g.front::jsonb)
             WITH ORDINALITY AS f(value, ord)
        """,
    ],
}


def downgrade() -> None:
    op.execute("DROP VIEW fronts")
    op.execute("DROP VIEW population")
    op.drop_index("ix_evaluation_failures_run_id", table_name="evaluation_failures")
    op.drop_table("evaluation_failures")
    op.drop_table("checkpoints")
    op.drop_table("generations")
    op.drop_table("genomes")
    op.drop_index("ix_runs_status", table_name="runs")
    op.drop_index("ix_runs_experiment_id", table_name="runs")
    op.drop_table("runs")
    op.drop_table("experiments")
