"""The schema revision: upgrading with Alembic and refusing databases at another revision."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import Connection, inspect, text
from sqlalchemy.exc import DBAPIError, OperationalError

from evoplat.errors import SchemaMismatchError, StoreError
from evoplat.store._revision import HEAD_REVISION, SchemaState, mismatch_message, schema_state_of
from evoplat.store._url import mask_url

if TYPE_CHECKING:
    from alembic.config import Config

# Alembic is imported only to upgrade a database or to name a revision this code does not
# expect: opening a database at the head revision (every command) reads the revision with one
# query, which keeps `evoplat status` fast (importing Alembic takes about 0.3 s). The revision
# expected, and the messages about another, are in _revision (no SQLAlchemy: the listing
# reader uses them too).

__all__ = [
    "HEAD_REVISION",
    "SchemaState",
    "alembic_config",
    "alembic_head",
    "head_revision",
    "known_revision",
    "lock_schema",
    "migrations_dir",
    "mismatch_message",
    "schema_state",
    "upgrade",
]


def migrations_dir() -> Path:
    """The installed ``evoplat_migrations`` package (Alembic's script location)."""
    spec = importlib.util.find_spec("evoplat_migrations")
    if spec is None or not spec.submodule_search_locations:
        raise SchemaMismatchError("evoplat's migrations are not installed (evoplat_migrations)")
    return Path(next(iter(spec.submodule_search_locations)))


def alembic_config(connection: Connection | None = None) -> Config:
    """An Alembic configuration built in code (no alembic.ini)."""
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    if connection is not None:
        cfg.attributes["connection"] = connection
    return cfg


def head_revision() -> str:
    """The revision this evoplat's code expects."""
    return HEAD_REVISION


def alembic_head() -> str | None:
    """The head revision as Alembic reads it from the migration scripts."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def schema_state(connection: Connection) -> SchemaState:
    """Read the database's revision without changing anything."""
    tables = set(inspect(connection).get_table_names())
    versions: list[object] = []
    if "alembic_version" in tables:
        query = text("SELECT version_num FROM alembic_version")
        versions = list(connection.execute(query).scalars())
    return schema_state_of(tables, versions)


_SCHEMA_LOCK = 0x65766F706C6174  # "evoplat"
"""The Postgres advisory lock that serialises schema changes (one bigint key)."""


def lock_schema(connection: Connection) -> None:
    """Postgres: wait for other processes changing the schema; hold the lock until the
    connection's transaction ends."""
    connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({_SCHEMA_LOCK})")


def known_revision(revision: str) -> bool:
    """Whether this evoplat's migrations include ``revision``."""
    from alembic.script import ScriptDirectory

    script = ScriptDirectory.from_config(alembic_config())
    return any(rev.revision == revision for rev in script.walk_revisions())


def upgrade(connection: Connection) -> None:
    """Bring the database to the head revision (in the connection's transaction).

    Raises:
        StoreError: the database refused a migration (e.g. a Postgres ``search_path`` that
            names no existing schema, or a user who may not create tables), in one line.
    """
    from alembic import command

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
