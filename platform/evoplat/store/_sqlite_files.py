"""SQLite files: whether this user may write one, and how a reader opens one it may not."""

from __future__ import annotations

import logging
import os
import sqlite3
from contextlib import closing
from pathlib import Path
from urllib.parse import quote

from evoplat.errors import DatabaseUnavailableError, InputError, NotFoundError
from evoplat.store._errors import first_line

log = logging.getLogger("evoplat.store._sql")

_IMMUTABLE_NOTED: set[str] = set()
"""The SQLite files this process has said it opened immutable (it says so once per file)."""


def check_sqlite_file(path: str, *, must_exist: bool) -> None:
    """Refuse the SQLite path ``path`` of a ``--db`` when it names a directory, or nothing and
    the command may not create the database (``must_exist``), before anything is opened.

    Raises:
        InputError: a directory.
        NotFoundError: no file, and ``must_exist``.
    """
    if Path(path).is_dir():
        raise InputError(f"--db {path}: a directory, not a SQLite file (give the file's path)")
    if must_exist and not Path(path).exists():
        raise NotFoundError(
            f"no database at {path} (evoplat run or evoplat submit creates one; or give --db)"
        )


def _writable(path: str) -> bool:
    """Whether this process may write the SQLite file ``path``, its ``-wal`` and ``-shm`` (if
    they exist) and its folder (where SQLite creates and removes them)."""
    folder = os.path.dirname(os.path.abspath(path))
    files = [path, *(p for p in (path + "-wal", path + "-shm") if os.path.exists(p))]
    return os.access(folder, os.W_OK | os.X_OK) and all(
        os.access(f, os.R_OK | os.W_OK) for f in files
    )


def access_problem(path: str) -> str | None:
    """Why this user cannot write the SQLite file ``path`` (or create it), if permissions say."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        return f"{path} is a directory, not a SQLite file"
    if not os.path.exists(path):
        if not os.access(folder, os.W_OK | os.X_OK):
            return f"cannot create {path}: its folder {folder} is not writable by this user"
        return None
    if not os.access(path, os.R_OK):
        return f"database {path} cannot be read by this user"
    if not _writable(path):
        return (
            f"database {path} is read-only for this user (the file or its folder {folder} is "
            "not writable) and this command writes to it; work on a writable copy (evoplat "
            "status, show, export and evoplat.analysis read it as it is)"
        )
    return None


def sqlite_reader_uri(path: str, shown: str) -> str:
    """The ``file:`` URI a read-only store opens the SQLite file ``path`` with.

    ``mode=rw`` plus ``PRAGMA query_only`` when this user may write the file and its folder: a
    read-only connection could not remove the ``-wal`` and ``-shm`` it makes, so every reading
    command would leave them behind. Otherwise ``mode=ro``; and when SQLite cannot keep the WAL
    index even so (no ``-shm`` and a folder it cannot create one in), ``immutable=1``, which
    reads the file as it is without the WAL, said once per file.
    """
    if not os.path.exists(path):
        raise NotFoundError(f"no database at {path}")
    base = "file:" + quote(os.path.abspath(path))
    if _writable(path):
        return base + "?mode=rw"
    failure: sqlite3.Error | None = None
    for query in ("mode=ro", "mode=ro&immutable=1"):
        try:
            with closing(sqlite3.connect(base + "?" + query, uri=True, timeout=30.0)) as conn:
                conn.execute("SELECT count(*) FROM sqlite_master").fetchall()
        except sqlite3.OperationalError as exc:
            failure = failure or exc
            continue
        except sqlite3.DatabaseError as exc:  # e.g. "file is not a database"
            raise DatabaseUnavailableError(f"database {shown}: {first_line(exc)}") from None
        if "immutable" in query and path not in _IMMUTABLE_NOTED:
            _IMMUTABLE_NOTED.add(path)
            log.warning("%s", _immutable_note(path))
        return base + "?" + query
    if not os.access(path, os.R_OK):
        raise DatabaseUnavailableError(f"database {path} cannot be read by this user")
    raise DatabaseUnavailableError(f"database {shown}: {first_line(failure or Exception())}")


def _immutable_note(path: str) -> str:
    wal = path + "-wal"
    unread = os.path.getsize(wal) if os.path.exists(wal) else 0
    note = (
        f"{path} is read as an immutable file (SQLite cannot create {os.path.basename(path)}"
        "-shm in its read-only folder): if a run is writing to it, what is shown may be stale"
    )
    if unread:
        note += (
            f"; its -wal file holds {unread} bytes of recent commits that are not read (copy "
            "the database with its -wal into a writable folder to see them)"
        )
    return note
