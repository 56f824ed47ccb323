"""The SQLAlchemy store, for SQLite (the default) and Postgres: the :class:`Store` contract on
its parts - the connections (:mod:`._database`), the leases (:mod:`._leases`), the generation
write (:mod:`._generation_write`), the reader (:mod:`._reader`) and the managing of experiments
(:mod:`._admin`) - plus the schema and the experiments. Every operation of a Postgres store is
tried again while its connection is lost.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Concatenate, ParamSpec, TypeVar

from sqlalchemy.exc import IntegrityError, OperationalError, SQLAlchemyError

from evoplat.errors import (
    ExperimentExistsError,
    SchemaMismatchError,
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
)
from evoplat.store import _tables as tables
from evoplat.store._admin import Admin
from evoplat.store._contract import DeletedRows, GenerationRow, Store, StoreReader, TableName
from evoplat.store._database import Database
from evoplat.store._generation_write import GenerationWriter
from evoplat.store._leases import Leases
from evoplat.store._reader import SnapshotReader
from evoplat.store._schema import (
    known_revision,
    lock_schema,
    mismatch_message,
    schema_state,
    upgrade,
)
from evoplat.store._sqlite_files import check_sqlite_file
from evoplat.store._url import resolve_url, sqlite_path

log = logging.getLogger(__name__)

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
    if path is not None:
        check_sqlite_file(path, must_exist=read_only or not initialize)
    store = SqlStore(url, read_only=read_only)
    try:
        store.retry(lambda: store.check_schema(initialize=initialize and not read_only))
    except BaseException:
        store.close()
        raise
    return store


class SqlStore(Store):
    """The :class:`Store` contract on SQLAlchemy (SQLite or Postgres).

    With ``read_only`` nothing is ever written (see :func:`open_store`).

    Raises:
        DatabaseUnavailableError: the SQLite file cannot be read, or written (if not
            ``read_only``).
    """

    def __init__(self, url: str, *, read_only: bool = False):
        self._db = Database(url, read_only=read_only)
        self._leases = Leases(self._db)
        self._writer = GenerationWriter(self._db, self._leases)
        self._admin = Admin(self._db)
        self.url = self._db.url

    @property
    def dialect(self) -> str:
        return self._db.dialect

    @property
    def read_only(self) -> bool:
        return self._db.read_only

    @property
    def is_sqlite(self) -> bool:
        return self._db.is_sqlite

    @property
    def retry_seconds(self) -> float:
        """How long an operation whose Postgres connection was lost is tried again."""
        return self._db.retry_seconds

    @retry_seconds.setter
    def retry_seconds(self, seconds: float) -> None:
        self._db.retry_seconds = seconds

    def retry(self, operation: Callable[[], _T]) -> _T:
        """``operation()``, tried again while its Postgres connection is lost (see
        :meth:`Database.retry`)."""
        return self._db.retry(operation)

    def clock(self) -> float:
        """Now by the clock leases are judged by (the Postgres server's; this host's for
        SQLite)."""
        return self._db.clock()

    def close(self) -> None:
        self._db.close()

    # -- schema ------------------------------------------------------------------------------

    def check_schema(self, *, initialize: bool) -> None:
        """Refuse a database at another revision; create the schema in an empty one.

        A read-only store only reads (its transaction takes no write lock)."""
        if self._db.read_only:
            with self._db.read() as conn:
                state = schema_state(conn)
            if state.up_to_date:
                return
            raise SchemaMismatchError(mismatch_message(state, self.url))
        try:
            with self._db.engine.begin() as conn:
                state = schema_state(conn)
                if state.up_to_date:
                    return
                if not self._db.is_sqlite:  # (SQLite: BEGIN IMMEDIATE holds the lock already)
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
        except (OperationalError, self._db.dbapi.OperationalError) as exc:
            raise self._db.cannot_write(exc) from exc
        except SQLAlchemyError as exc:
            raise self._db.refused(exc) from exc
        raise SchemaMismatchError(mismatch_message(state, self.url))

    @_retried
    def upgrade_schema(self) -> tuple[str | None, str]:
        """Run every pending migration; returns (revision before, revision after)."""
        try:
            with self._db.engine.begin() as conn:
                if not self._db.is_sqlite:
                    lock_schema(conn)
                before = schema_state(conn)
                unknown = before.current is not None and not known_revision(before.current)
                if unknown or (before.current is None and not before.empty):
                    raise SchemaMismatchError(mismatch_message(before, self.url))
                upgrade(conn)
                return before.current, schema_state(conn).head
        except (OperationalError, self._db.dbapi.OperationalError) as exc:
            raise self._db.cannot_write(exc) from exc
        except SQLAlchemyError as exc:
            raise self._db.refused(exc) from exc

    @_retried
    def schema(self) -> tuple[str | None, str, bool]:
        """(current revision, head revision, empty) without changing anything."""
        try:
            with self._db.engine.connect() as conn:
                state = schema_state(conn)
        except (OperationalError, self._db.dbapi.OperationalError) as exc:
            raise self._db.unavailable(exc) from exc
        except SQLAlchemyError as exc:
            raise self._db.refused(exc) from exc
        return state.current, state.head, state.empty

    # -- reading -----------------------------------------------------------------------------

    @contextmanager
    def snapshot(self) -> Iterator[StoreReader]:
        with self._db.read() as conn:
            yield SnapshotReader(conn)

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

    def sampled_generation_rows(
        self, run_ids: Sequence[int], every: int
    ) -> Iterator[GenerationRow]:
        with self.snapshot() as r:
            yield from r.sampled_generation_rows(run_ids, every)

    @_retried
    def members(self, run_id: int, generation: int) -> tuple[list[int], list[int], int]:
        with self.snapshot() as r:
            return r.members(run_id, generation)

    @_retried
    def genome_count(self, run_ids: Sequence[int]) -> int:
        with self.snapshot() as r:
            return r.genome_count(run_ids)

    @_retried
    def row_count(self, table: TableName, run_ids: Sequence[int]) -> int:
        with self.snapshot() as r:
            return r.row_count(table, run_ids)

    @_retried
    def last_fronts(self, run_ids: Sequence[int]) -> dict[int, tuple[int, list[int]]]:
        with self.snapshot() as r:
            return r.last_fronts(run_ids)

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
        with self._db.write() as conn:
            try:
                exp_id = conn.execute(
                    tables.experiments.insert().returning(tables.experiments.c.id),
                    {
                        "name": experiment.name,
                        "spec": dumps(experiment.spec),
                        "job_file": experiment.job_file,
                        "code_version": experiment.code_version,
                        "seed": experiment.seed,
                        "created_at": now,
                    },
                ).scalar_one()
            except IntegrityError as exc:  # the only unique key: the name
                raise ExperimentExistsError(
                    f'an experiment named "{experiment.name}" already exists in {self.url} '
                    "(choose another name with --name, or another --db)"
                ) from exc
            if experiment.runs:
                conn.execute(
                    tables.runs.insert(),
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
                            "generations": r.generations,
                            "created_at": now,
                        }
                        for r in experiment.runs
                    ],
                )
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
        return self._leases.claim(
            owner,
            limit=limit,
            lease_seconds=lease_seconds,
            statuses=statuses,
            experiment_id=experiment_id,
            expired=expired,
            takeover=takeover,
        )

    @_retried
    def undo_claim(self, owner: str, run: RunRecord) -> None:
        self._leases.undo(owner, run)

    @_retried
    def renew_leases(self, owner: str, run_ids: Sequence[int], lease_seconds: float) -> set[int]:
        return self._leases.renew(owner, run_ids, lease_seconds)

    def record_generation(self, owner: str, record: GenerationRecord, lease_seconds: float) -> None:
        self._writer.record(owner, record, lease_seconds)

    @_retried
    def finish_run(self, owner: str, run_id: int) -> None:
        self._leases.set_final(owner, run_id, "finished", None)

    @_retried
    def fail_run(self, owner: str, run_id: int, error: str) -> None:
        self._leases.set_final(owner, run_id, "failed", error)

    @_retried
    def release_runs(self, owner: str, run_ids: Sequence[int], status: str) -> None:
        self._leases.release(owner, run_ids, status)

    def record_failures(self, failures: Sequence[FailureRecord]) -> None:
        self._writer.failures(failures)

    # -- managing experiments (each tries itself again: see Admin) ----------------------------

    def check_not_held(self, experiment_id: int, *, dead_holders: Sequence[str] = ()) -> None:
        self._admin.check_not_held(experiment_id, dead_holders)

    def delete_experiment(
        self, experiment_id: int, *, dead_holders: Sequence[str] = ()
    ) -> DeletedRows:
        return self._admin.delete(experiment_id, dead_holders)

    def rename_experiment(
        self, experiment_id: int, name: str, *, dead_holders: Sequence[str] = ()
    ) -> ExperimentRecord:
        return self._admin.rename(experiment_id, name, dead_holders)

    def requeue_runs(
        self,
        experiment_id: int,
        statuses: Sequence[str] = ("failed",),
        *,
        dead_holders: Sequence[str] = (),
    ) -> list[RunRecord]:
        return self._admin.requeue(experiment_id, statuses, dead_holders)
