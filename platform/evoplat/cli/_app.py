"""The ``evoplat`` command: one typer app, one module per command group."""

from __future__ import annotations

from typing import Annotated

import typer

from evoplat import __version__
from evoplat.cli import _db, _evaluate, _export, _reproduce, _run, _status
from evoplat.cli._common import configure_logging, out

app = typer.Typer(
    name="evoplat",
    help="Evolutionary-robotics experiments on Ray, recorded in SQLite or Postgres.\n\n"
    "Quick start: evoplat run jobs/quickstart.toml, then evoplat status.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        out.print(f"evoplat {__version__}", markup=False)
        raise typer.Exit()


@app.callback()
def main_callback(
    verbose: Annotated[
        int, typer.Option("--verbose", "-v", count=True, help="More log output (-vv for debug).")
    ] = 0,
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Evolutionary-robotics experiments on Ray, recorded in SQLite or Postgres."""
    configure_logging(verbose)


app.command("run")(_run.run)
app.command("submit")(_run.submit_cmd)
app.command("work")(_run.work)
app.command("resume")(_run.resume)
app.command("status")(_status.status)
app.command("show")(_status.show)
app.command("export")(_export.export)
app.command("evaluate")(_evaluate.evaluate)
app.command("reproduce")(_reproduce.reproduce)
app.add_typer(_db.app, name="db")
