"""SQLite: genomes and generations become ordinary rowid tables.

As WITHOUT ROWID tables their rows lived in the primary-key B-tree; with several runs writing
at once every insert landed inside another run's key range, pages split half full, and a GRN
genome row (hundreds of bytes) took over 2 KB of file. As rowid tables the rows are appended in
arrival order and only the small primary-key index splits. Postgres tables are heaps with a
separate primary-key index already: nothing changes there.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from __future__ import annotations

import re

from alembic import op
from sqlalchemy import text

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

TABLES = ("genomes", "generations")


def upgrade() -> None:
    _rebuild(without_rowid=False)


def downgrade() -> None:
    _rebuild(without_rowid=True)


def _rebuild(*, without_rowid: bool) -> None:
    bind = op.get_bind()
    if bind.dialect.name != "sqlite":
        return
    schema = dict(
        bind.execute(
            text("SELECT name, sql FROM sqlite_master WHERE type IN ('table', 'view')")
        ).all()
    )
    views = [name for name in ("population", "fronts") if name in schema]
    # The views read generations; SQLite checks every view when a table is renamed.
    for name in views:
        op.execute(f"DROP VIEW {name}")
    for table in TABLES:
        ddl = schema[table].rstrip()
        body = ddl.removesuffix("WITHOUT ROWID").rstrip()
        # After a rename SQLite keeps the name quoted: CREATE TABLE "genomes" (...).
        new, found = re.subn(
            rf'^CREATE TABLE\s+"?{table}"?\s*\(', f"CREATE TABLE _{table}_rebuilt (", body
        )
        assert found == 1, f"unexpected DDL for {table}: {ddl[:60]}"
        op.execute(new + (" WITHOUT ROWID" if without_rowid else ""))
        op.execute(f"INSERT INTO _{table}_rebuilt SELECT * FROM {table} ORDER BY run_id, 2")
        op.execute(f"DROP TABLE {table}")
        op.execute(f"ALTER TABLE _{table}_rebuilt RENAME TO {table}")
    for name in views:
        op.execute(schema[name])
