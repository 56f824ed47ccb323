"""The ``evoplat`` command: one typer app, one module per command group."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from evoplat._version import package_version
from evoplat.cli import (
    _dashboard,
    _db,
    _evaluate,
    _export,
    _manage,
    _replay,
    _report,
    _reproduce,
    _run,
    _status,
)
from evoplat.cli._click import click_exceptions
from evoplat.cli._common import configure_logging, fail, out
from evoplat.cli._help import command_path, epilog, given_value, plain_message, tidy

# `evoplat` or `evoplat db` without a command shows the help (click >= 8.2 raises this for it).
_NO_ARGS_IS_HELP: Any = getattr(click_exceptions, "NoArgsIsHelpError", ())


class _OneLineErrors(TyperGroup):
    """The ``evoplat`` group: a usage error (a missing argument, an unknown option, a value
    out of range) is one line, ``error: ... (see: evoplat CMD --help)``, exit status 2, like
    every other error, instead of click's usage block."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        tidy(self)
        argv = list(sys.argv[1:] if args is None else args)
        try:
            result = super().main(
                args,
                prog_name,
                complete_var,
                standalone_mode=False,
                windows_expand_args=windows_expand_args,
                **extra,
            )
            code = result if isinstance(result, int) else 0
        except _NO_ARGS_IS_HELP as exc:
            exc.show()
            code = exc.exit_code
        except click_exceptions.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "evoplat"
            if where == "evoplat":
                where = command_path(self, argv)
            param = getattr(exc, "param", None)
            value = given_value(argv, param.opts) if param is not None else None
            text = plain_message(exc.format_message(), value)
            code = fail(f"{text} (see: {where} --help)", exc.exit_code).exit_code
        except click_exceptions.ClickException as exc:
            code = fail(exc.format_message(), exc.exit_code).exit_code
        except typer.Abort:
            code = fail("aborted", 1).exit_code
        if standalone_mode:
            sys.exit(code)
        return code


app = typer.Typer(
    cls=_OneLineErrors,
    name="evoplat",
    help="Evolutionary-robotics experiments on Ray, recorded in SQLite or Postgres.\n\n"
    "Quick start: evoplat run jobs/quickstart.toml, then evoplat status.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        out.print(f"evoplat {package_version()}", markup=False)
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


_COMMANDS: dict[str, Callable[..., None]] = {
    "run": _run.run,
    "submit": _run.submit_cmd,
    "work": _run.work,
    "resume": _run.resume,
    "status": _status.status,
    "show": _status.show,
    "export": _export.export,
    "evaluate": _evaluate.evaluate,
    "replay": _replay.replay,
    "report": _report.report,
    "dashboard": _dashboard.dashboard,
    "reproduce": _reproduce.reproduce,
    "delete": _manage.delete,
    "rename": _manage.rename,
    "requeue": _manage.requeue,
}
for _name, _fn in _COMMANDS.items():
    app.command(_name, epilog=epilog(_name))(_fn)
for _name in ("upgrade", "check"):
    _db.app.registered_commands[("upgrade", "check").index(_name)].epilog = epilog(f"db {_name}")
app.add_typer(_db.app, name="db")
