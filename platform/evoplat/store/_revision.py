"""The schema revision this evoplat expects, and what is said of a database at another one,
importing no SQLAlchemy: :mod:`._schema` (the SQL store) and :mod:`._listing` (the listing
reader) judge a database's revision with these."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from evoplat._shell import shell_quote
from evoplat.errors import SchemaMismatchError

HEAD_REVISION = "0004"
"""The revision this evoplat's code expects: the last migration in ``migrations/versions``
(tests/store/test_migrations.py checks that Alembic finds the same head)."""


@dataclass(frozen=True)
class SchemaState:
    """Where a database stands: its revision (``None`` if it has none) and whether it is empty."""

    current: str | None
    head: str
    empty: bool

    @property
    def up_to_date(self) -> bool:
        return self.current == self.head


def schema_state_of(tables: Iterable[str], versions: Iterable[object]) -> SchemaState:
    """The state of a database whose tables (those SQLAlchemy's inspector lists: the default
    schema's, not views) are ``tables`` and whose ``alembic_version`` rows hold ``versions``
    (read only when that table is among ``tables``).

    Raises:
        SchemaMismatchError: several revisions (not a history evoplat writes).
    """
    found = [str(v) for v in versions]
    if len(found) > 1:
        raise SchemaMismatchError(
            "the database has several schema revisions "
            f"({', '.join(sorted(found))}); it is not an evoplat database"
        )
    return SchemaState(
        current=found[0] if found else None, head=HEAD_REVISION, empty=not list(tables)
    )


def mismatch_message(state: SchemaState, masked_url: str) -> str:
    """One line that says what is wrong with the revision and what to run."""
    db = f"--db {shell_quote(masked_url, always=True)}"
    if state.current is None:
        if state.empty:
            return f"database {masked_url} has no evoplat schema yet; run: evoplat db upgrade {db}"
        return (
            f"database {masked_url} has tables but no evoplat schema revision; "
            "it is not an evoplat database (use another --db)"
        )
    # Alembic (through _schema) is imported only here: a database at another revision.
    from evoplat.store._schema import known_revision

    if known_revision(state.current):
        return (
            f"database {masked_url} is at schema revision {state.current}, this evoplat needs "
            f"{state.head}; run: evoplat db upgrade {db}"
        )
    return (
        f"database {masked_url} is at schema revision {state.current}, which is newer than "
        f"this evoplat knows ({state.head}); upgrade evoplat to use it"
    )
