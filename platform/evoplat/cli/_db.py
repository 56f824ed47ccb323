"""``db upgrade`` and ``db check``: the database schema."""

from __future__ import annotations

from pathlib import Path

import typer

from evoplat._shell import shell_quote
from evoplat.cli._common import DbOption, JsonOption, cli_errors, fail, out, print_json

app = typer.Typer(help="The run database's schema (Alembic migrations).", no_args_is_help=True)


@app.command()
@cli_errors
def upgrade(db: DbOption = None) -> None:
    """Create the schema, or bring it to this evoplat's revision."""
    from evoplat.store import SqlStore, resolve_url

    store = SqlStore(resolve_url(db))
    try:
        before, after = store.upgrade_schema()
    finally:
        store.close()
    if before == after:
        out.print(f"{store.url}: already at schema revision {after}", markup=False)
    else:
        out.print(f"{store.url}: schema revision {before or '(none)'} -> {after}", markup=False)


@app.command()
@cli_errors
def check(db: DbOption = None, json_: JsonOption = False) -> None:
    """Say whether the database is at this evoplat's schema revision (exit 1 if not)."""
    from evoplat.store import SqlStore, resolve_url, sqlite_path

    url = resolve_url(db)
    path = sqlite_path(url)
    if path is not None and not Path(path).exists():
        raise fail(
            f"no database at {path} (evoplat db upgrade --db {shell_quote(path)} creates one)", 1
        )
    store = SqlStore(url, read_only=True)
    try:
        current, head, empty = store.schema()
    finally:
        store.close()
    ok = current == head
    if json_:
        print_json({"url": store.url, "current": current, "head": head, "up_to_date": ok})
    elif ok:
        out.print(f"{store.url}: schema revision {current} (up to date)", markup=False)
    if not ok:
        from evoplat.store import SchemaState, mismatch_message

        message = mismatch_message(SchemaState(current, head, empty), store.url)
        if json_:
            raise typer.Exit(1)
        raise fail(message, 1)
