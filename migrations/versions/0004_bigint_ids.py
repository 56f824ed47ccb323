"""Postgres: every id column becomes BIGINT (64 bits), as SQLite's INTEGER already is.

Within the documented limits a run may hold more than 2^31 genomes (10^7 generations of
10^4), and a 32-bit column refused ids from users (`evoplat show 3000000000`: "integer out of
range" instead of "no run"). Changed: the ids of experiments, runs and evaluation failures
(with their sequences), every run_id, genome ids, parent ids, lineage ids, best genome ids and
the views' genome_id. SQLite is left exactly as it is: its INTEGER holds 64 bits, and an
``INTEGER PRIMARY KEY`` must stay the rowid (migration 0002).

Postgres rewrites each changed table (and its indexes) under an exclusive lock: on a large
database the upgrade takes a while, and no driver may work it meanwhile (drivers of this
evoplat refuse a database at an older revision anyway).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-24
"""

from __future__ import annotations

from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

COLUMNS = {
    "experiments": ("id",),
    "runs": ("id", "experiment_id"),
    "genomes": ("run_id", "genome_id", "parent_id", "lineage_id"),
    "generations": ("run_id", "best_genome_id"),
    "checkpoints": ("run_id",),
    "lineages": ("run_id", "lineage_id", "parent_lineage_id"),
    "evaluation_failures": ("id", "run_id", "genome_id"),
}
"""The id columns, tables in foreign-key order (referenced before referring)."""

SEQUENCES = (("experiments", "id"), ("runs", "id"), ("evaluation_failures", "id"))
"""The columns whose ids a sequence gives (SERIAL: a sequence ``AS integer``)."""


def upgrade() -> None:
    _change("bigint")


def downgrade() -> None:
    # Fails (and changes nothing: one transaction) if an id above 2^31 - 1 is stored.
    _change("integer")


def _change(to: str) -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    # The views read generations.run_id; Postgres cannot change a column a view reads.
    op.execute("DROP VIEW fronts")
    op.execute("DROP VIEW population")
    for table, columns in COLUMNS.items():
        changes = ", ".join(f"ALTER COLUMN {c} TYPE {to}" for c in columns)
        op.execute(f"ALTER TABLE {table} {changes}")
    for table, column in SEQUENCES:
        # AS changes the sequence's maximum with its type (it was the old type's maximum).
        op.execute(
            "DO $$ BEGIN EXECUTE 'ALTER SEQUENCE ' || "
            f"pg_get_serial_sequence('{table}', '{column}') || ' AS {to}'; END $$"
        )
    for statement in _views(to):
        op.execute(statement)


def _views(to: str) -> list[str]:
    """Revision 0001's Postgres views, with genome ids of type ``to``."""
    return [
        f"""
        CREATE VIEW population AS
        SELECT g.run_id, g.generation, (p.ord - 1)::int AS position,
               p.value::{to} AS genome_id,
               (g.front::jsonb @> to_jsonb(p.value::{to})) AS in_front
        FROM generations g
        CROSS JOIN LATERAL jsonb_array_elements_text(g.population::jsonb)
             WITH ORDINALITY AS p(value, ord)
        """,
        f"""
        CREATE VIEW fronts AS
        SELECT g.run_id, g.generation, (f.ord - 1)::int AS position,
               (SELECT (p.ord - 1)::int
                FROM jsonb_array_elements_text(g.population::jsonb) WITH ORDINALITY AS p(value, ord)
                WHERE p.value = f.value LIMIT 1) AS population_position,
               f.value::{to} AS genome_id
        FROM generations g
        CROSS JOIN LATERAL jsonb_array_elements_text(g.front::jsonb)
             WITH ORDINALITY AS f(value, ord)
        """,
    ]
