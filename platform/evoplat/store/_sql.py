"""The SQLAlchemy store, for SQLite (the default) and Postgres.

SQLite: WAL journal (readers never block the writer), ``synchronous = NORMAL`` (a committed
generation survives the writer being killed; on power loss the last commits may be lost, never
half of one), a 30 s busy timeout, and ``BEGIN IMMEDIATE`` for writes so that writers queue on
the lock instead of failing. Postgres: claims use ``FOR UPDATE SKIP LOCKED``; snapshots read at
``REPEATABLE READ``.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import closing, contextmanager, suppress
from dataclasses import replace
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, TypeVar, cast
from urllib.parse import quote

from sqlalchemy import (
    ColumnElement,
    Connection,
    Engine,
    Table,
    and_,
    bindparam,
    create_engine,
    event,
    func,
    or_,
    select,
    text,
    update,
)
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.pool import QueuePool

from evoplat._faults import crash_pending, crash_point, disconnect_due
from evoplat._process import process_tag, tag_of_owner, this_process
from evoplat.errors import (
    DatabaseUnavailableError,
    ExperimentExistsError,
    InputError,
    LeaseLostError,
    NotFoundError,
    SchemaMismatchError,
    StoreError,
)
from evoplat.records import (
    Checkpoint,
    ExperimentRecord,
    FailureRecord,
    GenerationRecord,
    GenomeRecord,
    NewExperiment,
    RunRecord,
    dumps,
    dumps_numbers,
)
from evoplat.store._contract import Store, StoreReader, TableName
from evoplat.store._models import (
    CheckpointRow,
    EvaluationFailure,
    Experiment,
    Generation,
    Genome,
    Lineage,
    Run,
)
from evoplat.store._schema import (
    known_revision,
    lock_schema,
    mismatch_message,
    schema_state,
    upgrade,
)
from evoplat.store._url import mask_url, resolve_url, sqlite_path

log = logging.getLogger(__name__)

_experiments = cast(Table, Experiment.__table__)
_runs = cast(Table, Run.__table__)
_genomes = cast(Table, Genome.__table__)
_generations = cast(Table, Generation.__table__)
_checkpoints = cast(Table, CheckpointRow.__table__)
_failures = cast(Table, EvaluationFailure.__table__)
_lineages = cast(Table, Lineage.__table__)

_ROW_BATCH = 5000
_PG_ROWS_PER_INSERT = 1000

RETRY_SECONDS = 60.0
"""How long a Postgres store keeps trying an operation whose connection was lost (a
terminated session, a restarting server) before it gives up with the database error."""

_P = ParamSpec("_P")
_T = TypeVar("_T")


def _retried(
    method: Callable[Concatenate[SqlStore, _P], _T],
) -> Callable[Concatenate[SqlStore, _P], _T]:
    """The store method, tried again (see :meth:`SqlStore.retry`) when its connection is lost.

    Only for methods that may safely run again after a write whose commit landed unseen."""

    @functools.wraps(method)
    def retrying(self: SqlStore, /, *args: _P.args, **kwargs: _P.kwargs) -> _T:
        return self.retry(lambda: method(self, *args, **kwargs))

    return retrying


def loads(value: str | None) -> Any:
    return None if value is None else json.loads(value)


def open_store(
    db: str | None = None, *, initialize: bool = True, read_only: bool = False
) -> SqlStore:
    """Open the run database ``db`` (see :func:`resolve_url`) and check its schema.

    Only with ``initialize`` (and not ``read_only``) is a database created: a SQLite file that
    does not exist, or the schema of an empty database. Otherwise a missing SQLite file is
    refused before anything is opened, so nothing is left behind (no file, no ``-wal``).

    With ``read_only`` the store never writes (SQLite: ``query_only``, or the file opened
    read-only when this user may not write it or its folder; Postgres: read-only sessions), so a
    database another user owns can be read. When SQLite cannot keep the WAL index of such a
    file (a read-only folder without its ``-shm``), the file is opened immutable and a warning
    says, once per file, that the data may be stale.

    Raises:
        NotFoundError: no SQLite file at the path, and the store may not create one.
        DatabaseUnavailableError: the database cannot be reached, or a SQLite file (or its
            folder) is not writable and the store is not ``read_only``.
        SchemaMismatchError: the database is at another schema revision.
    """
    url = resolve_url(db)
    path = sqlite_path(url)
    if path is not None and Path(path).is_dir():
        raise InputError(f"--db {path}: a directory, not a SQLite file (give the file's path)")
    if (read_only or not initialize) and path is not None and not Path(path).exists():
        raise NotFoundError(
            f"no database at {path} (evoplat run or evoplat submit creates one; or give --db)"
        )
    store = SqlStore(url, read_only=read_only)
    try:
        store.retry(lambda: store.check_schema(initialize=initialize and not read_only))
    except BaseException:
        store.close()
        raise
    return store


_IMMUTABLE_NOTED: set[str] = set()
"""The SQLite files this process has said it opened immutable (it says so once per file)."""


def _writable(path: str) -> bool:
    """Whether this process may write the SQLite file ``path``, its ``-wal`` and ``-shm`` (if
    they exist) and its folder (where SQLite creates and removes them)."""
    folder = os.path.dirname(os.path.abspath(path))
    files = [path, *(p for p in (path + "-wal", path + "-shm") if os.path.exists(p))]
    return os.access(folder, os.W_OK | os.X_OK) and all(
        os.access(f, os.R_OK | os.W_OK) for f in files
    )


def _access_problem(path: str) -> str | None:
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


def _sqlite_reader_uri(path: str, shown: str) -> str:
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
            raise DatabaseUnavailableError(f"database {shown}: {_first_line(exc)}") from None
        if "immutable" in query and path not in _IMMUTABLE_NOTED:
            _IMMUTABLE_NOTED.add(path)
            log.warning("%s", _immutable_note(path))
        return base + "?" + query
    if not os.access(path, os.R_OK):
        raise DatabaseUnavailableError(f"database {path} cannot be read by this user")
    raise DatabaseUnavailableError(f"database {shown}: {_first_line(failure or Exception())}")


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


class SqlStore(Store):
    """The :class:`Store` contract on SQLAlchemy (SQLite or Postgres)."""

    def __init__(self, url: str, *, read_only: bool = False):
        """A store on ``url`` (connections are made when first needed).

        With ``read_only`` nothing is ever written (see :func:`open_store`); a SQLite file is
        opened at once, to choose how it can be read. Without it, a SQLite file that this user
        may not write (or create) is refused at once, whatever the command would have written.

        Raises:
            DatabaseUnavailableError: the SQLite file cannot be read, or written (if not
                ``read_only``).
        """
        self._raw_url = url
        self.url = mask_url(url)
        self.dialect = url.split(":", 1)[0].split("+", 1)[0]
        self.read_only = read_only
        path = sqlite_path(url)
        problem = None if path is None or read_only else _access_problem(path)
        if problem is not None:
            raise DatabaseUnavailableError(problem)
        self._reader_uri = (
            None if path is None or not read_only else _sqlite_reader_uri(path, self.url)
        )
        self._engine = self._make_engine(write=not read_only)
        self._read_engine = (
            self._make_engine(write=False) if self.is_sqlite and not read_only else self._engine
        )
        self._dbapi: Any = self._engine.dialect.dbapi
        self._sql = _hot_sql_sqlite() if self.is_sqlite else _hot_sql_postgres()
        self._hot_lock = threading.Lock()
        self._hot: Any = None
        self.retry_seconds = RETRY_SECONDS
        self._retrying = threading.local()
        self._reached = False  # whether a connection to the server ever succeeded
        if not self.is_sqlite:
            event.listen(self._engine, "connect", self._on_connect)
        self._clock_checked = False

    @property
    def is_sqlite(self) -> bool:
        return self.dialect == "sqlite"

    def _on_connect(self, _dbapi_conn: Any, _record: Any) -> None:
        self._reached = True

    # -- lost connections --------------------------------------------------------------------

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
            deadline = time.monotonic() + self.retry_seconds
            pause = 0.05
            while True:
                try:
                    return operation()
                except DatabaseUnavailableError as exc:
                    reached = self._reached or _session_ended_by_server(exc)
                    if not reached or time.monotonic() + pause > deadline:
                        raise
                    log.warning("%s; trying again in %.2f s", exc, pause)
                time.sleep(pause)
                pause = min(2 * pause, 2.0)
        finally:
            self._retrying.active = False

    def clock(self) -> float:
        """Now, in seconds since the epoch, by the clock that leases are judged by: the
        Postgres server's (so that drivers whose clocks disagree still agree on which lease
        has expired), or this host's for SQLite (a file on one host)."""
        if self.is_sqlite:
            return time.time()
        with self._read() as conn:
            now = float(conn.execute(text(_SERVER_CLOCK)).scalar_one())
        if not self._clock_checked:
            self._clock_checked = True
            skew = time.time() - now
            if abs(skew) > _CLOCK_SKEW_WARNING:
                log.warning(
                    "this host's clock is %.0f s %s the database server's; leases are judged "
                    "by the server's clock, but times shown from this host are off",
                    abs(skew),
                    "ahead of" if skew > 0 else "behind",
                )
        return now

    # -- engines -----------------------------------------------------------------------------

    def _make_engine(self, *, write: bool) -> Engine:
        if self.is_sqlite:
            reader_uri = self._reader_uri

            def _open_reader() -> Any:
                assert reader_uri is not None
                return sqlite3.connect(reader_uri, uri=True, timeout=30.0, check_same_thread=False)

            # A pool keeps connections open: closing the last connection to a WAL database
            # checkpoints and removes the WAL, which would cost a millisecond per transaction.
            engine = create_engine(
                self._raw_url,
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
            self._raw_url,
            pool_size=4,
            max_overflow=8,
            pool_pre_ping=True,
            # The tag names this process as a lease owner does (host:pid:start), so that a
            # driver taking over an expired lease can end the sessions of a hung holder.
            connect_args={
                "connect_timeout": 10,
                "application_name": _session_name(process_tag(*this_process())),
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
    def _write(self) -> Iterator[Connection]:
        try:
            with self._engine.begin() as conn:
                if not self.is_sqlite:
                    conn.exec_driver_sql(_IDLE_WRITE_TIMEOUT)
                yield conn
        except (OperationalError, self._dbapi.OperationalError) as exc:
            raise self._unavailable(exc) from exc

    @contextmanager
    def _read(self) -> Iterator[Connection]:
        try:
            with self._read_engine.connect() as conn:
                if not self.is_sqlite:
                    conn = conn.execution_options(isolation_level="REPEATABLE READ")
                with conn.begin():
                    yield conn
        except (OperationalError, self._dbapi.OperationalError) as exc:
            raise self._unavailable(exc) from exc

    def _unavailable(self, exc: Exception) -> DatabaseUnavailableError:
        # A SQLAlchemy error wraps the driver's (orig); one raised in a connect event is raw.
        return DatabaseUnavailableError(
            f"database {self.url}: {_first_line(getattr(exc, 'orig', None) or exc)}"
        )

    @contextmanager
    def _hot_transaction(self) -> Iterator[Any]:
        """A cursor in a write transaction on a connection kept for the hot path."""
        with self._hot_lock:
            if self._hot is None:
                try:
                    self._hot = self._engine.raw_connection()
                except (OperationalError, self._dbapi.OperationalError) as exc:
                    raise self._unavailable(exc) from exc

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
                except self._dbapi.Error:
                    self._drop_hot()
                if isinstance(exc, self._dbapi.OperationalError):
                    self._drop_hot()
                    raise DatabaseUnavailableError(
                        f"database {self.url}: {_first_line(exc)}"
                    ) from exc
                if isinstance(exc, self._dbapi.Error):
                    raise StoreError(f"the database refused a write: {_first_line(exc)}") from exc
                raise
            finally:
                with suppress(self._dbapi.Error):
                    cursor.close()

    def _drop_hot(self) -> None:
        hot, self._hot = self._hot, None
        if hot is not None:
            with suppress(Exception):
                hot.invalidate()

    def close(self) -> None:
        with self._hot_lock:
            if self._hot is not None:
                self._hot.close()
                self._hot = None
        self._engine.dispose()
        if self._read_engine is not self._engine:
            self._read_engine.dispose()

    # -- schema ------------------------------------------------------------------------------

    def check_schema(self, *, initialize: bool) -> None:
        """Refuse a database at another revision; create the schema in an empty one.

        A read-only store only reads (its transaction takes no write lock)."""
        if self.read_only:
            with self._read() as conn:
                state = schema_state(conn)
            if state.up_to_date:
                return
            raise SchemaMismatchError(mismatch_message(state, self.url))
        try:
            with self._engine.begin() as conn:
                state = schema_state(conn)
                if state.up_to_date:
                    return
                if not self.is_sqlite:  # (SQLite: BEGIN IMMEDIATE holds the lock already)
                    # Processes that open a new database at once create its schema one by
                    # one: the first creates it, the others then find it created.
                    lock_schema(conn)
                    state = schema_state(conn)
                    if state.up_to_date:
                        return
                if state.empty and state.current is None and initialize:
                    log.info("creating the evoplat schema in %s", self.url)
                    upgrade(conn)
                    return
        except (OperationalError, self._dbapi.OperationalError) as exc:
            raise self._cannot_write(exc) from exc
        raise SchemaMismatchError(mismatch_message(state, self.url))

    def _cannot_write(self, exc: Exception) -> DatabaseUnavailableError:
        """The error of a failed first write: for a SQLite file that this user may not write
        (or create), one line naming the file; otherwise the database's own error."""
        path = sqlite_path(self._raw_url)
        name = str(getattr(getattr(exc, "orig", exc), "sqlite_errorname", ""))
        if path is not None and name.startswith(("SQLITE_READONLY", "SQLITE_CANTOPEN")):
            problem = _access_problem(path)
            if problem is not None:
                return DatabaseUnavailableError(problem)
        return self._unavailable(exc)

    @_retried
    def upgrade_schema(self) -> tuple[str | None, str]:
        """Run every pending migration; returns (revision before, revision after)."""
        try:
            with self._engine.begin() as conn:
                if not self.is_sqlite:
                    lock_schema(conn)
                before = schema_state(conn)
                unknown = before.current is not None and not known_revision(before.current)
                if unknown or (before.current is None and not before.empty):
                    raise SchemaMismatchError(mismatch_message(before, self.url))
                upgrade(conn)
                return before.current, schema_state(conn).head
        except (OperationalError, self._dbapi.OperationalError) as exc:
            raise self._cannot_write(exc) from exc

    @_retried
    def schema(self) -> tuple[str | None, str, bool]:
        """(current revision, head revision, empty) without changing anything."""
        try:
            with self._engine.connect() as conn:
                state = schema_state(conn)
        except (OperationalError, self._dbapi.OperationalError) as exc:
            raise self._unavailable(exc) from exc
        return state.current, state.head, state.empty

    # -- reading -----------------------------------------------------------------------------

    @contextmanager
    def snapshot(self) -> Iterator[StoreReader]:
        with self._read() as conn:
            yield _Reader(conn)

    @_retried
    def experiment(self, ref: str | int) -> ExperimentRecord:
        with self.snapshot() as r:
            return r.experiment(ref)

    @_retried
    def experiments(self) -> list[ExperimentRecord]:
        with self.snapshot() as r:
            return r.experiments()

    @_retried
    def runs(
        self, experiment_id: int | None = None, statuses: Sequence[str] | None = None
    ) -> list[RunRecord]:
        with self.snapshot() as r:
            return r.runs(experiment_id, statuses)

    @_retried
    def run(self, run_id: int) -> RunRecord:
        with self.snapshot() as r:
            return r.run(run_id)

    def rows(self, table: TableName, run_ids: Sequence[int]) -> Iterator[tuple[object, ...]]:
        with self.snapshot() as r:
            yield from r.rows(table, run_ids)

    @_retried
    def genomes(self, run_id: int, genome_ids: Sequence[int]) -> list[GenomeRecord]:
        with self.snapshot() as r:
            return r.genomes(run_id, genome_ids)

    @_retried
    def ancestry(self, run_id: int, genome_id: int) -> list[GenomeRecord]:
        with self.snapshot() as r:
            return r.ancestry(run_id, genome_id)

    @_retried
    def checkpoint(self, run_id: int) -> Checkpoint | None:
        with self.snapshot() as r:
            return r.checkpoint(run_id)

    # -- writing -----------------------------------------------------------------------------

    @_retried
    def create_experiment(self, experiment: NewExperiment) -> ExperimentRecord:
        now = time.time()
        try:
            with self._write() as conn:
                exp_id = conn.execute(
                    _experiments.insert().returning(_experiments.c.id),
                    {
                        "name": experiment.name,
                        "spec": dumps(experiment.spec),
                        "job_file": experiment.job_file,
                        "code_version": experiment.code_version,
                        "seed": experiment.seed,
                        "created_at": now,
                    },
                ).scalar_one()
                if experiment.runs:
                    conn.execute(
                        _runs.insert(),
                        [
                            {
                                "experiment_id": exp_id,
                                "point_index": r.point_index,
                                "replicate": r.replicate,
                                "seed": r.seed,
                                "params": dumps(r.params),
                                "point": dumps(r.point),
                                "status": "queued",
                                "generation": None,
                                "generations": r.params["experiment"]["generations"],
                                "created_at": now,
                            }
                            for r in experiment.runs
                        ],
                    )
        except IntegrityError as exc:
            if "name" in str(exc.orig).lower() or "unique" in str(exc.orig).lower():
                raise ExperimentExistsError(
                    f'an experiment named "{experiment.name}" already exists in {self.url} '
                    "(choose another name with --name, or another --db)"
                ) from None
            raise
        return self.experiment(exp_id)

    def claim_runs(
        self,
        owner: str,
        *,
        limit: int,
        lease_seconds: float,
        statuses: Sequence[str] = ("queued",),
        experiment_id: int | None = None,
        expired: bool = False,
        takeover: Sequence[str] = (),
    ) -> list[RunRecord]:
        if limit <= 0 or not (statuses or expired or takeover):
            return []
        # A claim whose commit landed unseen (the connection lost) is found again by its
        # moment: the runs it took are running, held by ``owner``, with that heartbeat.
        tried: list[float] = []

        def claim() -> list[RunRecord]:
            return self._claim_once(
                owner, limit, lease_seconds, statuses, experiment_id, expired, takeover, tried
            )

        return self.retry(claim)

    def _claim_once(
        self,
        owner: str,
        limit: int,
        lease_seconds: float,
        statuses: Sequence[str],
        experiment_id: int | None,
        expired: bool,
        takeover: Sequence[str],
        tried: list[float],
    ) -> list[RunRecord]:
        with self._write() as conn:
            now = self._now(conn)
            conds: list[ColumnElement[bool]] = (
                [_runs.c.status.in_(list(statuses))] if statuses else []
            )
            if expired:
                conds.append(and_(_runs.c.status == "running", _runs.c.lease_expires_at < now))
            if takeover:
                conds.append(and_(_runs.c.status == "running", _runs.c.lease_owner.in_(takeover)))
            if tried:
                conds.append(
                    and_(
                        _runs.c.status == "running",
                        _runs.c.lease_owner == owner,
                        _runs.c.heartbeat_at.in_(tried),
                    )
                )
            tried.append(now)
            query = select(_runs.c.id).where(or_(*conds)).order_by(_runs.c.id).limit(limit)
            if experiment_id is not None:
                query = query.where(_runs.c.experiment_id == experiment_id)
            if not self.is_sqlite:
                query = query.with_for_update(skip_locked=True)
            ids = list(conn.execute(query).scalars())
            if expired and not self.is_sqlite and len(ids) < limit:
                freed = self._end_hung_holders(conn, now, ids, experiment_id)
                deadline = time.monotonic() + 2.0  # the ended sessions release their locks
                while freed and time.monotonic() < deadline:
                    time.sleep(0.05)
                    more = [i for i in conn.execute(query).scalars() if i not in ids]
                    ids += more[: limit - len(ids)]
                    freed -= set(more)
                ids.sort()
            if not ids:
                return []
            before = {r.id: r for r in _Reader(conn).runs_by_ids(ids)}
            conn.execute(
                update(_runs)
                .where(_runs.c.id.in_(ids))
                .values(
                    status="running",
                    lease_owner=owner,
                    lease_expires_at=now + lease_seconds,
                    heartbeat_at=now,
                    started_at=func.coalesce(_runs.c.started_at, now),
                    error=None,
                )
            )
            return [
                replace(run, claimed_from=_claim_fields(before[run.id]))
                for run in _Reader(conn).runs_by_ids(ids)
            ]

    def _end_hung_holders(
        self, conn: Connection, now: float, claimed: list[int], experiment_id: int | None
    ) -> set[int]:
        """Postgres: end the database sessions of drivers whose leases expired while their
        runs' rows are still locked (``SKIP LOCKED`` skipped them). Such a driver hangs in
        the middle of a write (SIGSTOP, a frozen host); until its sessions end, its runs could
        not be taken over. Its lease has expired, so they are not its runs any more; if it
        wakes, its writes are refused as for any lost lease. The runs are claimable at the
        next claim."""
        query = select(_runs.c.id, _runs.c.lease_owner).where(
            _runs.c.status == "running", _runs.c.lease_expires_at < now
        )
        if experiment_id is not None:
            query = query.where(_runs.c.experiment_id == experiment_id)
        stuck = [
            (run_id, holder)
            for run_id, holder in conn.execute(query)
            if run_id not in claimed and holder
        ]
        freed: set[int] = set()
        for holder in sorted({holder for _, holder in stuck}):
            tag = _session_name(tag_of_owner(holder))
            ended = conn.execute(
                text(
                    "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                    "WHERE application_name = :tag AND pid <> pg_backend_pid()"
                ),
                {"tag": tag},
            ).scalar()
            if ended:
                runs = sorted(r for r, h in stuck if h == holder)
                log.warning(
                    "ended %s database session(s) of driver %s, whose lease on run(s) %s "
                    "expired while it kept them locked",
                    ended,
                    holder,
                    ", ".join(map(str, runs)),
                )
                freed.update(runs)
        return freed

    def _now(self, conn: Connection) -> float:
        """Now by the clock leases are judged by (see :meth:`clock`), in ``conn``'s transaction."""
        if self.is_sqlite:
            return time.time()
        return float(conn.execute(text(_SERVER_CLOCK)).scalar_one())

    @_retried
    def undo_claim(self, owner: str, run: RunRecord) -> None:
        if run.claimed_from is None:
            raise ValueError(f"run {run.id}: not a record returned by claim_runs")
        with self._write() as conn:
            conn.execute(
                update(_runs)
                .where(
                    _runs.c.id == run.id,
                    _runs.c.lease_owner == owner,
                    _runs.c.status == "running",
                )
                .values(**run.claimed_from)
            )

    @_retried
    def renew_leases(self, owner: str, run_ids: Sequence[int], lease_seconds: float) -> set[int]:
        if not run_ids:
            return set()
        held = and_(
            _runs.c.id.in_(list(run_ids)),
            _runs.c.lease_owner == owner,
            _runs.c.status == "running",
        )
        with self._write() as conn:
            now = self._now(conn)
            conn.execute(
                update(_runs)
                .where(held)
                .values(lease_expires_at=now + lease_seconds, heartbeat_at=now)
            )
            return set(conn.execute(select(_runs.c.id).where(held)).scalars())

    def record_generation(self, owner: str, record: GenerationRecord, lease_seconds: float) -> None:
        if self.is_sqlite:
            self._write_generation(owner, record, lease_seconds)
            return

        def write() -> None:
            try:
                self._write_generation(owner, record, lease_seconds)
            except DatabaseUnavailableError:
                # The connection went away mid-write (a terminated session, a restarting
                # server, another driver ending this one's sessions): the commit may have
                # landed. Landed, the write is done; if not, and the run is still ours, the
                # DatabaseUnavailableError is raised again and the write tried again.
                if self._still_ours_after_lost_connection(owner, record.run_id, record.generation):
                    raise
                log.warning(
                    "run %s: the database connection was lost after generation %s was written; "
                    "continuing",
                    record.run_id,
                    record.generation,
                )

        self.retry(write)

    def _write_generation(self, owner: str, record: GenerationRecord, lease_seconds: float) -> None:
        # The hot path: thousands of generations a minute across runs. It uses the DBAPI
        # cursor directly (bound parameters throughout) because SQLAlchemy's per-statement
        # machinery would cost more than the writes themselves.
        now = time.time()
        run_id, g = record.run_id, record.generation
        # SQLite's lease times are this host's; Postgres's are the server's (see clock()).
        update_params: tuple[Any, ...] = (
            (g, now + lease_seconds, now, run_id, owner)
            if self.is_sqlite
            else (g, lease_seconds, run_id, owner)
        )
        if g > 0:
            update_params += (g - 1,)
        genome_rows = [(run_id, *row) for row in record.genome_rows]
        generation_row = (
            run_id,
            g,
            len(record.population),
            len(record.front),
            record.children,
            record.best_genome_id,
            dumps_numbers(record.summary),
            _id_list(record.population),
            _id_list(record.front),
            now,
        )
        checkpoint_row = (run_id, g, dumps(record.checkpoint))
        failure_rows = [
            (f.run_id, f.generation, f.genome_id, f.attempt, f.worker, f.error, now)
            for f in record.failures
        ]
        lineage_rows = [
            (
                run_id,
                ln.lineage_id,
                ln.born_generation,
                ln.ended_generation,
                ln.parent_lineage_id,
                ln.origin,
                dumps(ln.data),
            )
            for ln in record.lineages
        ]
        sql = self._sql
        advance = sql["advance_first" if g == 0 else "advance"]
        with self._hot_transaction() as cursor:
            if self.is_sqlite:
                cursor.execute(advance, update_params)
                updated = cursor.rowcount
                if updated == 1:
                    self._insert_many(cursor, "genomes", genome_rows)
                    cursor.execute(sql["generation"], generation_row)
                    cursor.execute(sql["checkpoint"], checkpoint_row)
                    self._insert_many(cursor, "failure", failure_rows)
                    for row in lineage_rows:  # an upsert: a lineage is written again as it ends
                        cursor.execute(sql["lineage"], row)
                    crash_point("record")
            else:
                # Postgres: every statement and the COMMIT in one round trip (psycopg's
                # pipeline mode). The lease check fails the transaction if it matched no row,
                # and the rest of the pipeline is then skipped. (A driver that hangs while the
                # pipeline is under way keeps its run's row locked, and the server's idle
                # timeout does not apply to a pipeline; claim_runs ends such a holder's
                # sessions once its lease has expired.)
                connection = cursor.connection
                checked = sql["advance_first_or_fail" if g == 0 else "advance_or_fail"]
                try:
                    with connection.pipeline() as pipeline:
                        cursor.execute(checked, update_params)
                        self._insert_many(cursor, "genomes", genome_rows)
                        cursor.execute(sql["generation"], generation_row)
                        cursor.execute(sql["checkpoint"], checkpoint_row)
                        self._insert_many(cursor, "failure", failure_rows)
                        for row in lineage_rows:
                            cursor.execute(sql["lineage"], row)
                        if crash_pending("record", kill=True):
                            pipeline.sync()  # killed once the statements ran, uncommitted
                        crash_point("record")  # (stopped: the statements sent, row locked)
                        cursor.execute("COMMIT")
                        if disconnect_due("record"):
                            pipeline.sync()  # committed; then the session ends, unread
                            cursor.execute("SELECT pg_terminate_backend(pg_backend_pid())")
                    updated = 1
                except self._dbapi.Error as exc:
                    if connection.broken or isinstance(exc, self._dbapi.OperationalError):
                        # The connection was lost, perhaps after the COMMIT landed: not a
                        # lease problem (record_generation finds out what was written).
                        raise
                    # The lease check (or an insert of a generation that is not ours to write,
                    # e.g. a duplicate) failed: report the lease or sequence problem.
                    with suppress(self._dbapi.Error):
                        connection.rollback()
                    problem = self._lease_problem(owner, run_id, g)
                    if problem is not None:
                        raise problem from None
                    raise
            if updated != 1:
                raise self._lease_problem(owner, run_id, g) or LeaseLostError(
                    f"run {run_id}: generation {g} was not recorded"
                )

    def _insert_many(self, cursor: Any, table: str, rows: list[tuple[Any, ...]]) -> None:
        if not rows:
            return
        if self.is_sqlite:  # sqlite3's executemany is a C loop: already fast
            cursor.executemany(self._sql[table], rows)
            return
        # Postgres: one multi-row INSERT per chunk is one round trip and one parse.
        prefix, one = self._sql[table].split(" VALUES ")
        for start in range(0, len(rows), _PG_ROWS_PER_INSERT):
            chunk = rows[start : start + _PG_ROWS_PER_INSERT]
            cursor.execute(
                f"{prefix} VALUES {', '.join([one] * len(chunk))}",
                [v for row in chunk for v in row],
            )

    def _still_ours_after_lost_connection(self, owner: str, run_id: int, generation: int) -> bool:
        """After a connection was lost in a generation's write: ``False`` if the write was
        committed all the same, ``True`` if the run is still ours and the generation is not
        written. Raises :class:`LeaseLostError` if the run is no longer ours, and
        :class:`DatabaseUnavailableError` if the database cannot be reached to tell."""
        row = self._lease_row(run_id)
        held = row is not None and row.lease_owner == owner and row.status == "running"
        if held and row.generation == generation:
            return False
        problem = _lease_problem_of(row, owner, run_id, generation)
        if problem is not None:
            raise problem from None
        return True

    def _lease_problem(self, owner: str, run_id: int, generation: int) -> LeaseLostError | None:
        """Why ``owner`` may not write ``generation`` of the run (``None``: it may)."""
        return _lease_problem_of(self._lease_row(run_id), owner, run_id, generation)

    def _lease_row(self, run_id: int) -> Any:
        """The run's status, lease owner and recorded generation (``None``: no such run)."""
        with self._read() as conn:
            return conn.execute(
                select(_runs.c.status, _runs.c.lease_owner, _runs.c.generation).where(
                    _runs.c.id == run_id
                )
            ).first()

    @_retried
    def _set_final(self, owner: str, run_id: int, status: str, error: str | None) -> None:
        now = time.time()
        with self._write() as conn:
            conn.execute(
                update(_runs)
                .where(_runs.c.id == run_id, _runs.c.lease_owner == owner)
                .values(
                    status=status,
                    lease_owner=None,
                    lease_expires_at=None,
                    finished_at=now,
                    error=error,
                )
            )

    def finish_run(self, owner: str, run_id: int) -> None:
        self._set_final(owner, run_id, "finished", None)

    def fail_run(self, owner: str, run_id: int, error: str) -> None:
        self._set_final(owner, run_id, "failed", error)

    @_retried
    def release_runs(self, owner: str, run_ids: Sequence[int], status: str) -> None:
        if not run_ids:
            return
        with self._write() as conn:
            conn.execute(
                update(_runs)
                .where(
                    _runs.c.id.in_(list(run_ids)),
                    _runs.c.lease_owner == owner,
                    _runs.c.status == "running",
                )
                .values(status=status, lease_owner=None, lease_expires_at=None)
            )

    def record_failures(self, failures: Sequence[FailureRecord]) -> None:
        if not failures:
            return
        now = time.time()
        first = failures[0]
        tried = False

        def insert() -> None:
            nonlocal tried
            with self._write() as conn:
                if (
                    tried
                    and conn.execute(
                        select(func.count()).where(
                            _failures.c.run_id == first.run_id,
                            _failures.c.attempt == first.attempt,
                            _failures.c.created_at == now,
                        )
                    ).scalar_one()
                ):
                    return  # the lost attempt's commit landed
                tried = True
                self._insert_failures(conn, failures, now)

        self.retry(insert)

    def _insert_failures(
        self, conn: Connection, failures: Sequence[FailureRecord], now: float
    ) -> None:
        conn.execute(
            _failures.insert(),
            [
                {
                    "run_id": f.run_id,
                    "generation": f.generation,
                    "genome_id": f.genome_id,
                    "attempt": f.attempt,
                    "worker": f.worker,
                    "error": f.error,
                    "created_at": now,
                }
                for f in failures
            ],
        )

    def execute_raw_for_tests(self, sql: str) -> list[tuple[Any, ...]]:
        """Run one read-only SQL statement (tests and benchmarks only)."""
        with self._read() as conn:
            return [tuple(r) for r in conn.execute(text(sql))]


_MAX_ROW_ID = 2**63 - 1


def _is_row_id(value: int) -> bool:
    """Whether ``value`` can be an id in the database (a signed 64-bit integer): a larger one
    names nothing, and SQLite refuses to even compare with it."""
    return 0 <= value <= _MAX_ROW_ID


class _Reader(StoreReader):
    """Reads on one open connection (one transaction)."""

    def __init__(self, conn: Connection):
        self._conn = conn

    def experiment(self, ref: str | int) -> ExperimentRecord:
        col = _experiments.c
        # An id is ASCII digits ("²" is a name) that fit the column; a name may be digits too.
        digits = isinstance(ref, str) and ref.isascii() and ref.isdigit()
        as_id = int(ref) if isinstance(ref, int) or digits else None
        row = None
        if as_id is not None and _is_row_id(as_id):
            row = self._conn.execute(select(_experiments).where(col.id == as_id)).first()
        if row is None and isinstance(ref, str):
            row = self._conn.execute(select(_experiments).where(col.name == ref)).first()
        if row is None:
            raise NotFoundError(f"no experiment {ref!r} (see: evoplat status)")
        return self._experiment(row)

    def experiments(self) -> list[ExperimentRecord]:
        rows = self._conn.execute(select(_experiments).order_by(_experiments.c.id)).all()
        return [self._experiment(r) for r in rows]

    def _experiment(self, row: Any) -> ExperimentRecord:
        counts = {
            status: n
            for status, n in self._conn.execute(
                select(_runs.c.status, func.count())
                .where(_runs.c.experiment_id == row.id)
                .group_by(_runs.c.status)
            )
        }
        return ExperimentRecord(
            id=row.id,
            name=row.name,
            spec=loads(row.spec),
            job_file=row.job_file,
            code_version=row.code_version,
            seed=row.seed,
            created_at=row.created_at,
            run_counts=counts,
        )

    def _run_query(self) -> Any:
        return (
            select(_runs, _experiments.c.name.label("experiment_name"), _generations.c.summary)
            .join(_experiments, _experiments.c.id == _runs.c.experiment_id)
            .outerjoin(
                _generations,
                and_(
                    _generations.c.run_id == _runs.c.id,
                    _generations.c.generation == _runs.c.generation,
                ),
            )
            .order_by(_runs.c.id)
        )

    def runs(
        self, experiment_id: int | None = None, statuses: Sequence[str] | None = None
    ) -> list[RunRecord]:
        query = self._run_query()
        if experiment_id is not None:
            query = query.where(_runs.c.experiment_id == experiment_id)
        if statuses is not None:
            query = query.where(_runs.c.status.in_(list(statuses)))
        return [_run(r) for r in self._conn.execute(query)]

    def runs_by_ids(self, ids: Sequence[int]) -> list[RunRecord]:
        query = self._run_query().where(_runs.c.id.in_(list(ids)))
        return [_run(r) for r in self._conn.execute(query)]

    def run(self, run_id: int) -> RunRecord:
        found = self.runs_by_ids([run_id]) if _is_row_id(run_id) else []
        if not found:
            raise NotFoundError(f"no run {run_id} (see: evoplat status)")
        return found[0]

    def rows(self, table: TableName, run_ids: Sequence[int]) -> Iterator[tuple[object, ...]]:
        for run_id in run_ids:
            yield from self._rows_of_run(table, run_id)

    def _rows_of_run(self, table: TableName, run_id: int) -> Iterator[tuple[object, ...]]:
        if table == "generations":
            c = _generations.c
            query = (
                select(
                    c.run_id,
                    c.generation,
                    c.population_size,
                    c.front_size,
                    c.children,
                    c.best_genome_id,
                    c.summary,
                )
                .where(c.run_id == run_id)
                .order_by(c.generation)
            )
        elif table == "genomes":
            c = _genomes.c
            query = (
                select(
                    c.run_id,
                    c.genome_id,
                    c.local_id,
                    c.parent_id,
                    c.lineage_id,
                    c.birth_generation,
                    c.operator,
                    c.data,
                    c.metrics,
                )
                .where(c.run_id == run_id)
                .order_by(c.genome_id)
            )
        elif table in ("population", "fronts"):
            yield from self._members_of_run(table, run_id)
            return
        elif table == "failures":
            c = _failures.c
            query = (
                select(
                    c.run_id, c.generation, c.genome_id, c.attempt, c.worker, c.error, c.created_at
                )
                .where(c.run_id == run_id)
                .order_by(c.id)
            )
        elif table == "lineages":
            c = _lineages.c
            query = (
                select(
                    c.run_id,
                    c.lineage_id,
                    c.born_generation,
                    c.ended_generation,
                    c.parent_lineage_id,
                    c.origin,
                    c.data,
                )
                .where(c.run_id == run_id)
                .order_by(c.lineage_id)
            )
        else:
            raise ValueError(f"unknown table {table!r}")
        result = self._conn.execution_options(yield_per=_ROW_BATCH).execute(query)
        for row in result:
            yield tuple(row)

    def _members_of_run(self, table: str, run_id: int) -> Iterator[tuple[object, ...]]:
        c = _generations.c
        query = (
            select(c.generation, c.population, c.front)
            .where(c.run_id == run_id)
            .order_by(c.generation)
        )
        for generation, population_text, front_text in self._conn.execution_options(
            yield_per=_ROW_BATCH
        ).execute(query):
            population, front = loads(population_text), loads(front_text)
            if table == "population":
                in_front = set(front)
                for position, gid in enumerate(population):
                    yield (run_id, generation, position, gid, gid in in_front)
            else:
                where = {gid: i for i, gid in enumerate(population)}
                for position, gid in enumerate(front):
                    yield (run_id, generation, position, where.get(gid), gid)

    def genomes(self, run_id: int, genome_ids: Sequence[int]) -> list[GenomeRecord]:
        if not genome_ids:
            return []
        c = _genomes.c
        found: dict[int, GenomeRecord] = {}
        wanted = list(dict.fromkeys(genome_ids))
        for start in range(0, len(wanted), 500):
            chunk = [g for g in wanted[start : start + 500] if _is_row_id(g)]
            if not (chunk and _is_row_id(run_id)):
                continue
            query = select(_genomes).where(c.run_id == run_id, c.genome_id.in_(chunk))
            for row in self._conn.execute(query):
                found[row.genome_id] = _genome(row)
        missing = [g for g in wanted if g not in found]
        if missing:
            raise NotFoundError(f"run {run_id} has no genome {missing[0]}")
        return [found[g] for g in genome_ids]

    def ancestry(self, run_id: int, genome_id: int) -> list[GenomeRecord]:
        if not (_is_row_id(run_id) and _is_row_id(genome_id)):
            raise NotFoundError(f"run {run_id} has no genome {genome_id}")
        query = text(
            """
            WITH RECURSIVE lineage(run_id, genome_id, parent_id, depth) AS (
                SELECT run_id, genome_id, parent_id, 0 FROM genomes
                WHERE run_id = :run_id AND genome_id = :genome_id
                UNION ALL
                SELECT g.run_id, g.genome_id, g.parent_id, lineage.depth + 1
                FROM genomes g JOIN lineage
                  ON g.run_id = lineage.run_id AND g.genome_id = lineage.parent_id
            )
            SELECT g.* FROM lineage JOIN genomes g
              ON g.run_id = lineage.run_id AND g.genome_id = lineage.genome_id
            ORDER BY lineage.depth
            """
        ).bindparams(bindparam("run_id", run_id), bindparam("genome_id", genome_id))
        rows = self._conn.execute(query).all()
        if not rows:
            raise NotFoundError(f"run {run_id} has no genome {genome_id}")
        return [_genome(r) for r in rows]

    def checkpoint(self, run_id: int) -> Checkpoint | None:
        row = self._conn.execute(
            select(_checkpoints).where(_checkpoints.c.run_id == run_id)
        ).first()
        if row is None:
            return None
        return Checkpoint(run_id=run_id, generation=row.generation, state=loads(row.state))


def _id_list(ids: Sequence[int]) -> str:
    return "[" + ",".join(map(str, ids)) + "]"


_ENDED_BY_SERVER = {"57P01", "57P02", "57P03"}
"""Postgres SQLSTATEs of a session the server ended or would not start: admin_shutdown
(``pg_terminate_backend``, a fast shutdown), crash_shutdown, cannot_connect_now (starting up)."""


def _session_ended_by_server(exc: BaseException) -> bool:
    """Whether ``exc`` (or what caused it) says that a server answered and then ended (or
    would not yet start) the session, rather than that no server answers at the address."""
    seen: BaseException | None = exc
    while seen is not None:
        for error in (seen, getattr(seen, "orig", None)):
            if getattr(error, "sqlstate", None) in _ENDED_BY_SERVER:
                return True
            if error is not None and "server closed the connection" in str(error):
                return True
        seen = seen.__cause__
    return False


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


_SESSION_PREFIX = "evoplat "
"""Postgres ``application_name`` of evoplat's sessions: this prefix and the process's tag."""


def _session_name(tag: str) -> str:
    """The ``application_name`` of the sessions of the process ``tag`` (at most 63 bytes)."""
    return (_SESSION_PREFIX + tag).encode()[:63].decode(errors="ignore")


_IDLE_WRITE_TIMEOUT = "SET LOCAL idle_in_transaction_session_timeout = '15s'"
"""Postgres ends a write transaction (other than a generation's: a pipeline, to which the
timeout does not apply) that is left idle for 15 s: a driver stopped (SIGSTOP, a hung host) in
the middle of one would otherwise hold its rows' locks for ever, and ``FOR UPDATE SKIP LOCKED``
claims would skip those runs even after their leases expired. evoplat's write transactions are
never idle for long."""


def _lease_problem_of(row: Any, owner: str, run_id: int, generation: int) -> LeaseLostError | None:
    """Why ``owner`` may not write ``generation`` of a run whose lease row is ``row``."""
    if row is None:
        return LeaseLostError(f"run {run_id} does not exist")
    if row.lease_owner != owner or row.status != "running":
        return LeaseLostError(
            f"run {run_id} is no longer held by this driver (status {row.status}, "
            f"held by {row.lease_owner or 'nobody'})"
        )
    expected = 0 if row.generation is None else row.generation + 1
    if generation == expected:
        return None
    return LeaseLostError(
        f"run {run_id}: generation {generation} does not follow the recorded generation "
        f"{row.generation}"
    )


def _or_fail(update: str) -> str:
    """``update`` as a statement that raises unless it changed exactly one row."""
    return f"WITH advanced AS ({update} RETURNING 1) SELECT 1 / (SELECT count(*) FROM advanced)"


_SERVER_CLOCK = "SELECT date_part('epoch', clock_timestamp())"
"""Postgres: the server's clock, in seconds since the epoch (a double)."""

_CLOCK_SKEW_WARNING = 5.0
"""Seconds by which this host's clock may differ from the database server's unremarked."""


def _hot_sql_sqlite() -> dict[str, str]:
    """The statements of :meth:`SqlStore.record_generation` for SQLite: the lease times are
    parameters (this host's clock)."""
    advance = (
        "UPDATE runs SET generation = ?, lease_expires_at = ?, heartbeat_at = ? "
        "WHERE id = ? AND lease_owner = ? AND status = 'running' AND "
    )
    return _hot_sql("?", advance)


def _hot_sql_postgres() -> dict[str, str]:
    """The statements of :meth:`SqlStore.record_generation` for Postgres: the lease times are
    the server's clock (the parameter is the lease's length)."""
    clock = "date_part('epoch', clock_timestamp())"
    advance = (
        f"UPDATE runs SET generation = %s, lease_expires_at = {clock} + %s, "
        f"heartbeat_at = {clock} WHERE id = %s AND lease_owner = %s AND status = 'running' AND "
    )
    return _hot_sql("%s", advance)


def _hot_sql(p: str, advance: str) -> dict[str, str]:
    """The statements of :meth:`SqlStore.record_generation`, with placeholder ``p``; ``advance``
    is the lease-checked update of the run's row, without its generation condition."""
    return {
        "advance_first": advance + "generation IS NULL",
        "advance": advance + f"generation = {p}",
        # Postgres: the same, failing the transaction (division by zero) when no row matched,
        # so that the whole write, its COMMIT included, can be sent in one pipeline.
        "advance_first_or_fail": _or_fail(advance + "generation IS NULL"),
        "advance_or_fail": _or_fail(advance + f"generation = {p}"),
        "genomes": (
            "INSERT INTO genomes (run_id, genome_id, local_id, parent_id, lineage_id, "
            "birth_generation, operator, data, metrics) VALUES "
            f"({p}, {p}, {p}, {p}, {p}, {p}, {p}, {p}, {p})"
        ),
        "generation": (
            "INSERT INTO generations (run_id, generation, population_size, front_size, "
            "children, best_genome_id, summary, population, front, recorded_at) VALUES "
            f"({p}, {p}, {p}, {p}, {p}, {p}, {p}, {p}, {p}, {p})"
        ),
        "failure": (
            "INSERT INTO evaluation_failures (run_id, generation, genome_id, attempt, worker, "
            f"error, created_at) VALUES ({p}, {p}, {p}, {p}, {p}, {p}, {p})"
        ),
        "lineage": (
            "INSERT INTO lineages (run_id, lineage_id, born_generation, ended_generation, "
            f"parent_lineage_id, origin, data) VALUES ({p}, {p}, {p}, {p}, {p}, {p}, {p}) "
            "ON CONFLICT (run_id, lineage_id) DO UPDATE SET "
            "ended_generation = excluded.ended_generation, data = excluded.data"
        ),
        "checkpoint": (
            f"INSERT INTO checkpoints (run_id, generation, state) VALUES ({p}, {p}, {p}) "
            "ON CONFLICT (run_id) DO UPDATE SET generation = excluded.generation, "
            "state = excluded.state"
        ),
    }


def _genome(row: Any) -> GenomeRecord:
    return GenomeRecord(
        genome_id=row.genome_id,
        local_id=row.local_id,
        parent_id=row.parent_id,
        lineage_id=row.lineage_id,
        birth_generation=row.birth_generation,
        operator=row.operator,
        data=bytes(row.data),
        metrics=loads(row.metrics),
    )


def _run(row: Any) -> RunRecord:
    return RunRecord(
        id=row.id,
        experiment_id=row.experiment_id,
        experiment=row.experiment_name,
        point_index=row.point_index,
        replicate=row.replicate,
        seed=row.seed,
        params=loads(row.params),
        point=loads(row.point),
        status=row.status,
        generation=row.generation,
        generations=row.generations,
        lease_owner=row.lease_owner,
        lease_expires_at=row.lease_expires_at,
        heartbeat_at=row.heartbeat_at,
        started_at=row.started_at,
        finished_at=row.finished_at,
        error=row.error,
        summary=loads(row.summary),
    )


def _claim_fields(run: RunRecord) -> dict[str, Any]:
    """The columns a claim changes, as they are in ``run``."""
    return {
        "status": run.status,
        "lease_owner": run.lease_owner,
        "lease_expires_at": run.lease_expires_at,
        "heartbeat_at": run.heartbeat_at,
        "started_at": run.started_at,
        "error": run.error,
    }
