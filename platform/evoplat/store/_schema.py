"""The schema revision: upgrading with Alembic and refusing databases at another revision."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, inspect
from sqlalchemy.exc import DBAPIError, OperationalError

from evoplat._shell import shell_quote
from evoplat.errors import SchemaMismatchError, StoreError
from evoplat.store._url import mask_url


def migrations_dir() -> Path:
    """The installed ``evoplat_migrations`` package (Alembic's script location)."""
    spec = importlib.util.find_spec("evoplat_migrations")
    if spec is None or not spec.submodule_search_locations:
        raise SchemaMismatchError("evoplat's migrations are not installed (evoplat_migrations)")
    return Path(next(iter(spec.submodule_search_locations)))


def alembic_config(connection: Connection | None = None) -> Config:
    """An Alembic configuration built in code (no alembic.ini)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    if connection is not None:
        cfg.attributes["connection"] = connection
    return cfg


def head_revision() -> str:
    """The revision this evoplat's code expects."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None
    return head


@dataclass(frozen=True)
class SchemaState:
    """Where a database stands: its revision (``None`` if it has none) and whether it is empty."""

    current: str | None
    head: str
    empty: bool

    @property
    def up_to_date(self) -> bool:
        return self.current == self.head


def schema_state(connection: Connection) -> SchemaState:
    """Read the database's revision without changing anything."""
    current = MigrationContext.configure(connection).get_current_revision()
    tables = set(inspect(connection).get_table_names())
    return SchemaState(current=current, head=head_revision(), empty=not tables)


_SCHEMA_LOCK = 0x65766F706C6174  # "evoplat"
"""The Postgres advisory lock that serialises schema changes (one bigint key)."""


def lock_schema(connection: Connection) -> None:
    """Postgres: wait for other processes changing the schema; hold the lock until the
    connection's transaction ends."""
    connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({_SCHEMA_LOCK})")


def known_revision(revision: str) -> bool:
    """Whether this evoplat's migrations include ``revision``."""
    script = ScriptDirectory.from_config(alembic_config())
    return any(rev.revision == revision for rev in script.walk_revisions())


def upgrade(connection: Connection) -> None:
    """Bring the database to the head revision (in the connection's transaction).

    Raises:
        StoreError: the database refused a migration (e.g. a Postgres ``search_path`` that
            names no existing schema, or a user who may not create tables), in one line.
    """
    try:
        command.upgrade(alembic_config(connection), "head")
    except OperationalError:
        raise  # the caller reports an unreachable database
    except DBAPIError as exc:
        url = mask_url(connection.engine.url.render_as_string(hide_password=False))
        text = str(exc.orig if exc.orig is not None else exc).strip()
        reason = text.splitlines()[0] if text else type(exc).__name__
        raise StoreError(
            f"database {url}: cannot create or upgrade the evoplat schema: {reason}"
        ) from None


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
    if known_revision(state.current):
        return (
            f"database {masked_url} is at schema revision {state.current}, this evoplat needs "
            f"{state.head}; run: evoplat db upgrade {db}"
        )
    return (
        f"database {masked_url} is at schema revision {state.current}, which is newer than "
        f"this evoplat knows ({state.head}); upgrade evoplat to use it"
    )
