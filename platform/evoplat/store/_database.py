"""The connections to a run database: its engines (SQLite pragmas, Postgres session settings),
the transactions evoplat opens, the connection kept for the generation write, the clock leases
are judged by, and trying again when a Postgres connection is lost.

SQLite: WAL journal (readers never block the writer), ``synchronous = NORMAL`` (a committed
generation survives the writer being killed; on power loss the last commits may be lost, never
half of one), a 30 s busy timeout, and ``BEGIN IMMEDIATE`` for writes so that writers queue on
the lock instead of failing. Postgres: snapshots read at ``REPEATABLE READ``.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import Any, TypeVar

from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.exc import OperationalError, SQLAlchemyError
from sqlalchemy.pool import QueuePool

from evoplat._process import process_tag, this_process
from evoplat.errors import DatabaseUnavailableError, StoreError
from evoplat.store._errors import first_line
from evoplat.store._session import (
    CONNECT_TIMEOUT,
    RETRY_SECONDS,
    check_clock_skew,
    retry_lost,
    session_name,
)
from evoplat.store._sqlite_files import access_problem, sqlite_reader_uri
from evoplat.store._url import mask_url, sqlite_path

_T = TypeVar("_T")

# The Postgres session's name and connect timeout, the clock-skew warning and the retry loop
# are in _session (no SQLAlchemy: the listing reader uses them too).

_IDLE_WRITE_TIMEOUT = "SET LOCAL idle_in_transaction_session_timeout = '15s'"
"""Postgres ends a write transaction (other than a generation's: a pipeline, to which the
timeout does not apply) that is left idle for 15 s: a driver stopped (SIGSTOP, a hung host) in
the middle of one would otherwise hold its rows' locks for ever, and ``FOR UPDATE SKIP LOCKED``
claims would skip those runs even after their leases expired. evoplat's write transactions are
never idle for long."""


_SERVER_CLOCK = "SELECT date_part('epoch', clock_timestamp())"
"""Postgres: the server's clock, in seconds since the epoch (a double)."""


class Database:
    """One run database's engines and connections (SQLite or Postgres).

    With ``read_only`` nothing is ever written (see :func:`evoplat.store.open_store`); a SQLite
    file is opened at once, to choose how it can be read. Without it, a SQLite file that this
    user may not write (or create) is refused at once, whatever the command would have written.

    Raises:
        DatabaseUnavailableError: the SQLite file cannot be read, or written (if not
            ``read_only``).
    """

    def __init__(self, url: str, *, read_only: bool = False):
        self.raw_url = url
        self.url = mask_url(url)
        self.dialect = url.split(":", 1)[0].split("+", 1)[0]
        self.read_only = read_only
        path = sqlite_path(url)
        problem = None if path is None or read_only else access_problem(path)
        if problem is not None:
            raise DatabaseUnavailableError(problem)
        self._reader_uri = (
            None if path is None or not read_only else sqlite_reader_uri(path, self.url)
        )
        self.engine = self._make_engine(write=not read_only)
        self.read_engine = (
            self._make_engine(write=False) if self.is_sqlite and not read_only else self.engine
        )
        self.dbapi: Any = self.engine.dialect.dbapi
        self._hot_lock = threading.Lock()
        self._hot: Any = None
        self.retry_seconds = RETRY_SECONDS
        self._retrying = threading.local()
        self._reached = False  # whether a connection to the server ever succeeded
        if not self.is_sqlite:
            event.listen(self.engine, "connect", self._on_connect)
        self._clock_checked = False

    @property
    def is_sqlite(self) -> bool:
        return self.dialect == "sqlite"

    def _on_connect(self, _dbapi_conn: Any, _record: Any) -> None:
        self._reached = True

    def retry(self, operation: Callable[[], _T]) -> _T:
        """``operation()``, tried again while its Postgres connection is lost.

        A session that the server ends (``pg_terminate_backend``, a restart, a network cut)
        raises :class:`DatabaseUnavailableError`; the operation is run again on a new
        connection, with growing pauses, for up to :attr:`retry_seconds`. A server that was
        never reached is not waited for (a wrong URL fails at once), and SQLite has no
        connection to lose. The operation must be safe to repeat when its first commit
        landed unseen. Nested calls are tried by the outermost only.
        """
        if self.is_sqlite or getattr(self._retrying, "active", False):
            return operation()
        self._retrying.active = True
        try:
            return retry_lost(operation, reached=lambda: self._reached, seconds=self.retry_seconds)
        finally:
            self._retrying.active = False

    def clock(self) -> float:
        """Now, in seconds since the epoch, by the clock that leases are judged by: the
        Postgres server's (so that drivers whose clocks disagree still agree on which lease
        has expired), or this host's for SQLite (a file on one host)."""
        if self.is_sqlite:
            return time.time()

        def read_clock() -> float:
            with self.read() as conn:
                return self.now(conn)

        now = self.retry(read_clock)
        if not self._clock_checked:
            self._clock_checked = True
            check_clock_skew(now)
        return now

    def now(self, conn: Connection) -> float:
        """Now by the clock leases are judged by (see :meth:`clock`), in ``conn``'s transaction."""
        if self.is_sqlite:
            return time.time()
        return float(conn.execute(text(_SERVER_CLOCK)).scalar_one())

    def _make_engine(self, *, write: bool) -> Engine:
        if self.is_sqlite:
            reader_uri = self._reader_uri

            def _open_reader() -> Any:
                assert reader_uri is not None
                return sqlite3.connect(reader_uri, uri=True, timeout=30.0, check_same_thread=False)

            # A pool keeps connections open: closing the last connection to a WAL database
            # checkpoints and removes the WAL, which would cost a millisecond per transaction.
            engine = create_engine(
                self.raw_url,
                poolclass=QueuePool,
                pool_size=4,
                max_overflow=8,
                connect_args={"timeout": 30.0, "check_same_thread": False},
                **({} if reader_uri is None else {"creator": _open_reader}),
            )
            begin = "BEGIN IMMEDIATE" if write else "BEGIN"

            @event.listens_for(engine, "connect")
            def _connect(dbapi_conn: Any, _record: Any) -> None:
                dbapi_conn.isolation_level = None  # evoplat emits BEGIN itself (below)
                cur = dbapi_conn.cursor()
                cur.execute("PRAGMA busy_timeout = 30000")
                if reader_uri is None:
                    cur.execute("PRAGMA journal_mode = WAL")
                    cur.execute("PRAGMA synchronous = NORMAL")
                    cur.execute("PRAGMA foreign_keys = ON")
                else:
                    # No journal mode: setting one writes, and the file is in WAL already.
                    cur.execute("PRAGMA query_only = ON")
                cur.close()

            @event.listens_for(engine, "begin")
            def _begin(conn: Connection) -> None:
                conn.exec_driver_sql(begin)

            return engine
        engine = create_engine(
            self.raw_url,
            pool_size=4,
            max_overflow=8,
            pool_pre_ping=True,
            # The tag names this process as a lease owner does (host:pid:start), so that a
            # driver taking over an expired lease can end the sessions of a hung holder.
            connect_args={
                "connect_timeout": CONNECT_TIMEOUT,
                "application_name": session_name(process_tag(*this_process())),
            },
        )

        @event.listens_for(engine, "connect")
        def _pg_connect(dbapi_conn: Any, _record: Any) -> None:
            # A commit need not wait for the server's disk. If the *server* crashes, the last
            # commits may be lost, each generation whole (never half): the driver stops with
            # a database error, and `evoplat resume` continues every run from the checkpoint
            # that survived, deterministically, so the results are the same. A killed driver
            # loses nothing that was committed.
            with dbapi_conn.cursor() as cur:
                cur.execute("SET synchronous_commit TO OFF")
                if self.read_only:
                    cur.execute("SET default_transaction_read_only TO on")
            dbapi_conn.commit()

        return engine

    @contextmanager
    def write(self) -> Iterator[Connection]:
        try:
            with self.engine.begin() as conn:
                if not self.is_sqlite:
                    conn.exec_driver_sql(_IDLE_WRITE_TIMEOUT)
                yield conn
        except (OperationalError, self.dbapi.OperationalError) as exc:
            raise self.unavailable(exc) from exc
        except SQLAlchemyError as exc:
            raise self.refused(exc) from exc

    @contextmanager
    def read(self) -> Iterator[Connection]:
        try:
            with self.read_engine.connect() as conn:
                if not self.is_sqlite:
                    conn = conn.execution_options(isolation_level="REPEATABLE READ")
                with conn.begin():
                    yield conn
        except (OperationalError, self.dbapi.OperationalError) as exc:
            raise self.unavailable(exc) from exc
        except SQLAlchemyError as exc:
            raise self.refused(exc) from exc

    def refused(self, exc: Exception) -> StoreError:
        """Any other database error, in one line: no SQLAlchemy error leaves the store."""
        return StoreError(f"database {self.url}: {first_line(getattr(exc, 'orig', None) or exc)}")

    def unavailable(self, exc: Exception) -> DatabaseUnavailableError:
        # A SQLAlchemy error wraps the driver's (orig); one raised in a connect event is raw.
        return DatabaseUnavailableError(
            f"database {self.url}: {first_line(getattr(exc, 'orig', None) or exc)}"
        )

    @contextmanager
    def hot_transaction(self) -> Iterator[Any]:
        """A cursor in a write transaction on a connection kept for the hot path."""
        with self._hot_lock:
            if self._hot is None:
                try:
                    self._hot = self.engine.raw_connection()
                except (OperationalError, self.dbapi.OperationalError) as exc:
                    raise self.unavailable(exc) from exc

            raw = self._hot.dbapi_connection
            cursor = raw.cursor()
            try:
                if self.is_sqlite:
                    cursor.execute("BEGIN IMMEDIATE")
                yield cursor
                raw.commit()
            except BaseException as exc:
                try:
                    raw.rollback()
                except self.dbapi.Error:
                    self.drop_hot()
                if isinstance(exc, self.dbapi.OperationalError):
                    self.drop_hot()
                    raise DatabaseUnavailableError(
                        f"database {self.url}: {first_line(exc)}"
                    ) from exc
                if isinstance(exc, self.dbapi.Error):
                    raise StoreError(f"the database refused a write: {first_line(exc)}") from exc
                raise
            finally:
                with suppress(self.dbapi.Error):
                    cursor.close()

    def drop_hot(self) -> None:
        hot, self._hot = self._hot, None
        if hot is not None:
            with suppress(Exception):
                hot.invalidate()

    def close(self) -> None:
        with self._hot_lock:
            if self._hot is not None:
                self._hot.close()
                self._hot = None
        self.engine.dispose()
        if self.read_engine is not self.engine:
            self.read_engine.dispose()

    def cannot_write(self, exc: Exception) -> DatabaseUnavailableError:
        """The error of a failed first write: for a SQLite file that this user may not write
        (or create), one line naming the file; otherwise the database's own error."""
        path = sqlite_path(self.raw_url)
        name = str(getattr(getattr(exc, "orig", exc), "sqlite_errorname", ""))
        if path is not None and name.startswith(("SQLITE_READONLY", "SQLITE_CANTOPEN")):
            problem = access_problem(path)
            if problem is not None:
                return DatabaseUnavailableError(problem)
        return self.unavailable(exc)
