"""What every command shares: options, one-line errors, signals, output helpers."""

from __future__ import annotations

import functools
import json
import logging
import math
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Annotated, Any, ParamSpec, TypeVar

import typer
from rich.console import Console

from evoplat.errors import EvoplatError
from evoplat.store import SqlStore, open_store

P = ParamSpec("P")
R = TypeVar("R")

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)

DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Database URL (sqlite:///FILE or postgresql+psycopg://USER@HOST/DB) or a SQLite "
        "file path. Default: $EVOPLAT_DB, else sqlite:///evoplat.db in this directory.",
        show_default=False,
    ),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print JSON for scripts.")]
RayAddressOption = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        help="HOST:PORT of an existing Ray cluster's head. Default: start a local Ray with one "
        "worker per core.",
        show_default=False,
    ),
]
InlineOption = Annotated[
    bool,
    typer.Option("--inline", help="Evaluate in this process instead of on Ray (for debugging)."),
]
WorkersOption = Annotated[
    int | None,
    typer.Option(
        "--workers",
        min=1,
        help="Workers of the local Ray (default: one per core).",
        show_default=False,
    ),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")]
LeaseOption = Annotated[
    float,
    typer.Option(
        "--lease-seconds", min=1.0, help="How long a run's lease lasts between heartbeats."
    ),
]


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` on stderr; return the Exit to raise."""
    err.print(f"error: {message}", markup=False)
    return typer.Exit(code)


def cli_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn evoplat's errors into one line on stderr and a non-zero exit status."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except EvoplatError as exc:
            raise fail(str(exc), exc.exit_code) from None
        except KeyboardInterrupt:
            raise fail("interrupted", 130) from None

    return wrapper


def open_db(db: str | None, *, initialize: bool = True) -> SqlStore:
    return open_store(db, initialize=initialize)


def db_hint(store: SqlStore, db: str | None) -> str:
    """`` --db '...'`` for follow-up commands, or nothing for the default database."""
    return f" --db '{store.url}'" if db else ""


NameOption = Annotated[
    str | None,
    typer.Option(
        "--name", help="Use this experiment name instead of the job file's.", show_default=False
    ),
]


def strict_json(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by ``None``, so that the JSON printed is
    strict (a metric not computed, such as GRN's ``q`` under ``modularity = "best"``, is NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def print_json(value: Any) -> None:
    sys.stdout.write(json.dumps(strict_json(value), indent=2, default=str) + "\n")


def plural(count: int, noun: str) -> str:
    """``1 run``, ``2 runs``."""
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def configure_logging(verbose: int) -> None:
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    logging.getLogger("evoplat").setLevel(level)


@contextmanager
def stop_on_signals(stop: Callable[[], None]) -> Iterator[list[int]]:
    """SIGINT/SIGTERM call ``stop`` once (finish cleanly); a second SIGINT aborts at once."""
    received: list[int] = []

    def handler(signum: int, _frame: Any) -> None:
        received.append(signum)
        if len(received) == 1:
            name = signal.Signals(signum).name
            err.print(
                f"{name}: stopping - the current generations are abandoned, nothing is "
                "half-written (press Ctrl-C again to abort at once)",
                markup=False,
            )
            stop()
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt

    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in previous:
        signal.signal(s, handler)
    try:
        yield received
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
