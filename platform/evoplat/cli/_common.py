"""What every command shares: options, one-line errors, signals, output helpers."""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from secrets import token_hex
from typing import IO, TYPE_CHECKING, Annotated, Any, ParamSpec, TypeVar

import typer
from rich.console import Console

from evoplat._shell import shell_quote
from evoplat.cli._click import click_exceptions
from evoplat.errors import EvoplatError, InputError

if TYPE_CHECKING:
    from evoplat.store import SqlStore

# The store (SQLAlchemy) is imported by the functions that open one, so that `evoplat --help`
# and commands that never open a database start at once.

P = ParamSpec("P")
R = TypeVar("R")

log = logging.getLogger("evoplat.cli")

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
MAX_LEASE_SECONDS = 86_400.0
"""A day: a lease must expire for a dead driver's runs to be taken over."""
LeaseOption = Annotated[
    float,
    typer.Option(
        "--lease-seconds",
        min=1.0,
        max=MAX_LEASE_SECONDS,
        help="How long a run's lease lasts between heartbeats (1 to 86400).",
    ),
]


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` on stderr; return the Exit to raise."""
    err.print(f"error: {one_line(message)}", markup=False)
    return typer.Exit(code)


def one_line(text: str) -> str:
    """``text`` on one line (an error is one line on stderr, whatever it quotes)."""
    return " ".join(part.strip() for part in text.strip().splitlines() if part.strip())


def cli_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn evoplat's errors into one line on stderr and a non-zero exit status.

    Anything else that escapes a command (a bug, or a database failing in a way evoplat does
    not know) is one line too, exit status 1, with every password of the command's database
    URL masked; ``evoplat -vv`` logs the traceback.
    """

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except EvoplatError as exc:
            raise fail(str(exc), exc.exit_code) from None
        except KeyboardInterrupt:
            raise fail("interrupted", 130) from None
        except (typer.Exit, typer.Abort, click_exceptions.ClickException):
            raise
        except Exception as exc:
            log.debug("unexpected error in evoplat %s", fn.__name__, exc_info=True)
            db = kwargs.get("db")
            raise fail(_unexpected(exc, db if isinstance(db, str) else None), 1) from None

    return wrapper


_DATABASE_MODULES = ("sqlalchemy", "alembic", "psycopg", "sqlite3")


def _unexpected(exc: Exception, db: str | None) -> str:
    """One line for an exception evoplat does not know, with every password masked."""
    from evoplat.store import ENV_VAR, mask_secrets, mask_url, resolve_url

    cause = getattr(exc, "orig", None) or exc  # SQLAlchemy wraps the driver's error
    text = one_line(str(cause)) or "(no message)"
    hint = "evoplat -vv shows where it happened"
    if type(exc).__module__.split(".")[0] in _DATABASE_MODULES:
        try:
            where = f"database {mask_url(resolve_url(db))}: "
        except EvoplatError:
            where = "database: "
        kind = type(cause).__name__
        message = f"{where}{text} (a database error evoplat does not know: {kind}; {hint})"
    else:
        message = f"unexpected {type(exc).__name__}: {text} (not an error evoplat knows; {hint})"
    return mask_secrets(message, db or os.environ.get(ENV_VAR))


def open_db(db: str | None, *, initialize: bool = True, read_only: bool = False) -> SqlStore:
    """The store at ``db`` (see :func:`evoplat.store.open_store`).

    Args:
        db: the ``--db`` option (``None``: ``$EVOPLAT_DB`` or the default).
        initialize: whether the command may create the database (``run``, ``submit``); a new
            SQLite file in a directory that does not exist is refused (exit status 2) before
            anything is opened. Without it a missing file is refused (exit status 2).
        read_only: the command only reads (``status``, ``show``, ``export``, ``replay``): it
            never creates or writes anything, and it can read a database it may not write.
    """
    from evoplat.store import open_store, resolve_url, sqlite_path

    url = resolve_url(db)
    path = sqlite_path(url)
    if initialize and not read_only and path is not None and not Path(path).exists():
        folder = Path(path).parent
        if not folder.is_dir():
            raise InputError(
                f"--db {url}: the directory {folder} does not exist (create it, or give "
                "another --db)"
            )
    return open_store(db, initialize=initialize, read_only=read_only)


def db_hint(store: SqlStore, db: str | None) -> str:
    """`` --db '...'`` for follow-up commands, or nothing for the default database."""
    return f" --db {shell_quote(store.url, always=True)}" if db else ""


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


def by_status(counts: Mapping[str, int]) -> str:
    """``8 finished, 2 queued``: run counts by status, in the order of the statuses' names."""
    return ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))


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


PROGRESS_SECONDS = "EVOPLAT_PROGRESS_SECONDS"
"""Environment variable: seconds between plain progress lines when stderr is not a terminal
(the driver's progress and export's)."""


def progress_seconds(default: float, console: Console | None = None) -> float:
    """The interval ``$EVOPLAT_PROGRESS_SECONDS`` sets, else ``default``. A value that is not a
    positive number is reported as a warning and the default used: a display setting is not
    worth refusing (or abandoning) the work."""
    text = os.environ.get(PROGRESS_SECONDS)
    if text is None or not text.strip():
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if math.isfinite(value) and value > 0:
        return value
    (console or err).print(
        f"warning: {PROGRESS_SECONDS} must be a positive number of seconds, not {text!r}; "
        f"writing progress every {default:g} s",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return default


def new_file(folder: Path, name: str, mode: int = 0o666) -> tuple[int, Path]:
    """A new empty file in ``folder``, open for writing, named ``.NAME.RANDOM.tmp``: its
    descriptor and path.

    It is created exclusively (``O_CREAT | O_EXCL | O_NOFOLLOW``) under a random name, so it is
    never a file or a symbolic link that someone who may write in ``folder`` planted there:
    writing it cannot write anywhere else. Its permissions are ``mode`` less the umask, as
    for a file made by ``open``.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    stem = os.fsdecode(os.fsencode(name)[:_TEMP_STEM])  # with the rest, at most 255 bytes
    while True:
        path = folder / f".{stem}.{token_hex(8)}.tmp"
        try:
            return os.open(path, flags, mode), path
        except FileExistsError:
            continue


_TEMP_STEM = 200
"""Bytes of the final name kept in a temporary file's name (a name has at most 255)."""


@contextmanager
def replacing(path: Path, *, binary: bool = False) -> Iterator[IO[Any]]:
    """A new file (see :func:`new_file`) beside ``path`` to write into, in text (UTF-8, lines
    as written) or ``binary``; renamed over ``path`` when the block ends, removed if it fails.
    A file at ``path`` is replaced whole or not at all; a symbolic link at ``path`` is
    replaced, its target left alone."""
    fd, tmp = new_file(path.parent, path.name)
    try:
        handle: IO[Any] = (
            os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")
        )
        with handle:
            yield handle
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to a new file beside ``path`` and rename it into place, so that a
    failed or interrupted command never leaves a partial page (see :func:`replacing`).

    Raises:
        typer.Exit: the file cannot be written (a full disk, a folder this user may not write
            in): one line, exit status 1, as for any write that fails; nothing is left behind
            and a file at ``path`` is unchanged.
    """
    existed = os.path.lexists(path)
    try:
        with replacing(path) as handle:
            handle.write(text)
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else one_line(str(exc)) or type(exc).__name__
        kept = "the file that was there is unchanged" if existed else "nothing was left there"
        raise fail(f"--out {path}: cannot write it ({reason}); {kept}", 1) from None


def check_out_file(path: Path, example: str) -> None:
    """Refuse an ``--out`` file that cannot be written, before any work is done."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise fail(f"--out {path}: the directory {folder} does not exist")
    if path.is_dir():
        raise fail(f"--out {path}: is a directory (give a file name, e.g. {path / example})")
