"""The store the dashboard reads, opened again when its SQLite file is replaced.

``mv new.db runs.db`` under a running dashboard leaves its pooled connections on the old file
(its inode lives on while they are open) and opens new ones on the new file, so that answers
would mix the two databases. Every request first compares the file at the path with the one
that was opened (device and inode); when they differ, it waits until no request uses the old
store, closes it (all its connections) and opens the path again, so that every later answer
is the new file's.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from evoplat.errors import EvoplatError
from evoplat.store import Store

Identity = tuple[int, int] | None
"""A file's device and inode, or ``None`` when nothing is at the path."""


class DatabaseReplacedError(EvoplatError):
    """The database file was replaced (or removed), and the file now at its path cannot be
    opened (the dashboard answers 503 until it can)."""


def _identity(path: str) -> Identity:
    try:
        found = os.stat(path)
    except OSError:
        return None
    return found.st_dev, found.st_ino


class Watched:
    """A store and, for a SQLite file, how to open it again when the file is replaced.

    Args:
        open_store: opens the database (read-only); called here at once, and again after a
            replacement.
        path: the SQLite file to watch (``None``: nothing to watch, e.g. Postgres).
    """

    def __init__(self, open_store: Callable[[], Store], path: str | None):
        self._open, self._path = open_store, path
        self.url: str
        """The database's URL, its password masked."""
        self._changed = threading.Condition()
        self._users = 0
        self._store: Store | None = None
        self._identity: Identity = None
        self._reopen()
        assert self._store is not None  # (_reopen raised otherwise)
        self.url = self._store.url

    @classmethod
    def fixed(cls, store: Store) -> Watched:
        """``store`` as it is: never opened again."""
        return cls(lambda: store, None)

    def _reopen(self) -> None:
        # The identity is read before the file is opened: a replacement between the two is
        # seen by the next request (and the file opened once more), never missed.
        self._identity = None if self._path is None else _identity(self._path)
        self._store = self._open()

    def _replaced(self) -> bool:
        return self._path is not None and _identity(self._path) != self._identity

    @contextmanager
    def use(self) -> Iterator[Store]:
        """The store to answer one request with, current when the request began; no request
        uses a store that is being replaced.

        Raises:
            DatabaseReplacedError: the file was replaced and the new one cannot be opened.
        """
        with self._changed:
            if self._store is None or self._replaced():
                while self._users:
                    self._changed.wait()
                self._replace()
            self._users += 1
            store = self._store
            assert store is not None
        try:
            yield store
        finally:
            with self._changed:
                self._users -= 1
                self._changed.notify_all()

    def _replace(self) -> None:
        if self._store is not None:
            self._store.close()
            self._store = None
        try:
            self._reopen()
        except EvoplatError as exc:
            self._store = None
            raise DatabaseReplacedError(
                f"the database file {self._path} was replaced or removed, and cannot be "
                f"opened again: {exc}"
            ) from exc

    def close(self) -> None:
        """Close the store (the dashboard stopped)."""
        with self._changed:
            if self._store is not None:
                self._store.close()
                self._store = None
