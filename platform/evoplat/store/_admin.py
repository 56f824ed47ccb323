"""Managing experiments: deleting one with everything recorded of it, renaming one, and putting
its failed (or interrupted) runs back in the queue.

Each operation is one write transaction that first checks that no live driver holds a run of
the experiment and then makes its change, so that no driver can claim a run in between:
Postgres locks the experiment's row and its runs' rows (``FOR UPDATE``; claims skip locked
rows), SQLite holds the write lock of ``BEGIN IMMEDIATE``. A run is held by a live driver when
it is ``running``, its lease has not expired (by the database's clock, as claims judge it) and
its holder is not one the caller knows to be dead.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import Connection, Table, bindparam, delete, select, update
from sqlalchemy.exc import IntegrityError, OperationalError

from evoplat._names import name_problem
from evoplat._process import parse_owner
from evoplat.errors import ExperimentExistsError, InputError, NotFoundError
from evoplat.records import ExperimentRecord, RunRecord, dumps
from evoplat.store import _tables as tables
from evoplat.store._contract import DeletedRows
from evoplat.store._database import Database
from evoplat.store._reader import SnapshotReader
from evoplat.store._tables import is_row_id, loads

REQUEUEABLE = ("failed", "interrupted")
"""The statuses :meth:`Admin.requeue` takes runs from."""

_LOCK_TIMEOUT = "SET LOCAL lock_timeout = '5s'"
"""Postgres: how long to wait for the experiment's rows. A driver's write keeps a run's row
locked for milliseconds; a row locked for longer is being written by a driver that holds it
(or hangs in the middle of a write), and the command is refused instead of waiting for it."""

_LOCK_NOT_AVAILABLE = "55P03"

_CHILD_TABLES: tuple[tuple[str, Table], ...] = (
    ("failures", tables.failures),
    ("lineages", tables.lineages),
    ("checkpoints", tables.checkpoints),
    ("generations", tables.generations),
    ("genomes", tables.genomes),
)
"""Every table whose rows belong to a run (their foreign keys name ``runs.id``), in the order
they are deleted. Population and front membership live in the generations' rows."""

_IDS_PER_STATEMENT = 500


class Admin:
    """The experiment operations on one database. Each is one transaction, tried again (see
    :meth:`Database.retry`) when a Postgres connection is lost; a retry after a commit that
    landed unseen reports what that commit did."""

    def __init__(self, db: Database):
        self._db = db

    # -- the checks --------------------------------------------------------------------------

    def check_not_held(self, experiment_id: int, dead_holders: Sequence[str]) -> None:
        """Raise the error of a held experiment now, without locking (a read)."""

        def check() -> None:
            with self._db.read() as conn:
                experiment = _experiment_row(conn, experiment_id, lock=False)
                runs = _run_rows(conn, experiment_id, lock=False)
                _refuse_held(experiment, runs, self._db.now(conn), dead_holders)

        self._db.retry(check)

    def _locked(
        self, conn: Connection, experiment_id: int, dead_holders: Sequence[str]
    ) -> tuple[Any, list[Any]]:
        """The experiment's row and its runs' rows, locked against claims, after checking
        that no live driver holds any of the runs."""
        lock = not self._db.is_sqlite
        try:
            if lock:
                conn.exec_driver_sql(_LOCK_TIMEOUT)
            experiment = _experiment_row(conn, experiment_id, lock=lock)
            runs = _run_rows(conn, experiment_id, lock=lock)
        except OperationalError as exc:
            if getattr(exc.orig, "sqlstate", None) != _LOCK_NOT_AVAILABLE:
                raise
            name = _name_of(self._db, experiment_id)
            raise InputError(
                f"{_named(name, experiment_id)}: its runs are being written by a driver that "
                "holds them; stop it (Ctrl-C or SIGTERM) or wait until it is done, then try "
                "again (see: evoplat status)"
            ) from None
        _refuse_held(experiment, runs, self._db.now(conn), dead_holders)
        return experiment, runs

    # -- the operations ----------------------------------------------------------------------

    def delete(self, experiment_id: int, dead_holders: Sequence[str]) -> DeletedRows:
        done: list[DeletedRows] = []

        def attempt() -> DeletedRows:
            with self._db.write() as conn:
                if done and not _exists(conn, experiment_id):
                    return done[0]  # the first attempt's commit landed unseen
                done.clear()
                experiment, runs = self._locked(conn, experiment_id, dead_holders)
                counts = dict.fromkeys((name for name, _ in _CHILD_TABLES), 0)
                run_ids = [r.id for r in runs]
                for start in range(0, len(run_ids), _IDS_PER_STATEMENT):
                    chunk = run_ids[start : start + _IDS_PER_STATEMENT]
                    for name, table in _CHILD_TABLES:
                        counts[name] += _deleted(conn, table, table.c.run_id, chunk)
                    _deleted(conn, tables.runs, tables.runs.c.id, chunk)
                conn.execute(
                    delete(tables.experiments).where(tables.experiments.c.id == experiment.id)
                )
                done.append(
                    DeletedRows(
                        experiment_id=experiment.id,
                        name=experiment.name,
                        runs=len(run_ids),
                        **counts,
                    )
                )
                return done[0]

        return self._db.retry(attempt)

    def rename(
        self, experiment_id: int, name: str, dead_holders: Sequence[str]
    ) -> ExperimentRecord:
        check_name(name)

        def attempt() -> ExperimentRecord:
            with self._db.write() as conn:
                experiment, runs = self._locked(conn, experiment_id, dead_holders)
                if experiment.name != name:
                    self._rename(conn, experiment, [r.id for r in runs], name)
                return SnapshotReader(conn).experiment(experiment_id)

        return self._db.retry(attempt)

    def _rename(self, conn: Connection, experiment: Any, run_ids: list[int], name: str) -> None:
        col = tables.experiments.c
        taken = conn.execute(
            select(col.id).where(col.name == name, col.id != experiment.id)
        ).first()
        if taken is not None:
            raise _name_taken(name, self._db.url)
        # The stored job and every run's parameters say the new name, as if the job had been
        # submitted under it (``--name``): submitting that job again continues this experiment.
        spec = loads(experiment.spec)
        document = spec.get("document") if isinstance(spec, dict) else None
        for holder in (document, spec):
            table = holder.get("experiment") if isinstance(holder, dict) else None
            if isinstance(table, dict) and "name" in table:
                table["name"] = name
        try:
            conn.execute(
                update(tables.experiments)
                .where(col.id == experiment.id)
                .values(name=name, spec=dumps(spec))
            )
        except IntegrityError as exc:  # the only unique key: the name
            raise _name_taken(name, self._db.url) from exc
        r = tables.runs.c
        rewrite = (
            update(tables.runs)
            .where(r.id == bindparam("run"))
            .values(params=bindparam("new_params"))
        )
        for start in range(0, len(run_ids), _IDS_PER_STATEMENT):
            chunk = run_ids[start : start + _IDS_PER_STATEMENT]
            changed = []
            for run_id, params_text in conn.execute(select(r.id, r.params).where(r.id.in_(chunk))):
                params = loads(params_text)
                table = params.get("experiment") if isinstance(params, dict) else None
                if isinstance(table, dict) and "name" in table:
                    table["name"] = name
                    changed.append({"run": run_id, "new_params": dumps(params)})
            if changed:
                conn.execute(rewrite, changed)

    def requeue(
        self, experiment_id: int, statuses: Sequence[str], dead_holders: Sequence[str]
    ) -> list[RunRecord]:
        wanted = set(statuses)
        if not wanted <= set(REQUEUEABLE):
            raise ValueError(
                f"only {' and '.join(REQUEUEABLE)} runs can be requeued, not {statuses}"
            )
        tried: list[int] = []

        def attempt() -> list[RunRecord]:
            with self._db.write() as conn:
                _, runs = self._locked(conn, experiment_id, dead_holders)
                # Not held by a live driver (checked above), a running run is interrupted: its
                # driver died or its lease expired.
                ids = [
                    r.id
                    for r in runs
                    if r.status in wanted or ("interrupted" in wanted and r.status == "running")
                ]
                if tried:  # runs that a first attempt whose commit landed unseen requeued
                    status = {r.id: r.status for r in runs}
                    ids = sorted(set(ids) | {i for i in tried if status.get(i) == "queued"})
                tried[:] = ids
                # Such a run continues from its last checkpoint when a driver claims it (or
                # starts again if it has none): its results are an unfailed run's. Its start
                # time stays; its end, error and lease are cleared.
                requeued: list[RunRecord] = []
                for start in range(0, len(ids), _IDS_PER_STATEMENT):
                    chunk = ids[start : start + _IDS_PER_STATEMENT]
                    conn.execute(
                        update(tables.runs)
                        .where(tables.runs.c.id.in_(chunk))
                        .values(
                            status="queued",
                            lease_owner=None,
                            lease_expires_at=None,
                            finished_at=None,
                            error=None,
                        )
                    )
                    requeued += SnapshotReader(conn).runs_by_ids(chunk)
                return requeued

        return self._db.retry(attempt)


def check_name(name: str) -> None:
    """Refuse a name that a job file could not give an experiment (the same rules)."""
    problem = name_problem(name)
    if problem is not None:
        raise InputError(f"new name {name!r}: {problem}")


def _experiment_row(conn: Connection, experiment_id: int, *, lock: bool) -> Any:
    if not is_row_id(experiment_id):
        raise NotFoundError(f"no experiment {experiment_id} (see: evoplat status)")
    query = select(tables.experiments).where(tables.experiments.c.id == experiment_id)
    if lock:
        query = query.with_for_update()
    row = conn.execute(query).first()
    if row is None:
        raise NotFoundError(f"no experiment {experiment_id} (see: evoplat status)")
    return row


def _exists(conn: Connection, experiment_id: int) -> bool:
    query = select(tables.experiments.c.id).where(tables.experiments.c.id == experiment_id)
    return conn.execute(query).first() is not None


def _run_rows(conn: Connection, experiment_id: int, *, lock: bool) -> list[Any]:
    r = tables.runs.c
    query = (
        select(r.id, r.status, r.lease_owner, r.lease_expires_at)
        .where(r.experiment_id == experiment_id)
        .order_by(r.id)
    )
    if lock:
        query = query.with_for_update()
    return list(conn.execute(query))


def _refuse_held(experiment: Any, runs: list[Any], now: float, dead_holders: Sequence[str]) -> None:
    """Raise if a live driver holds one of ``runs`` (judged as ``evoplat status`` does)."""
    dead = set(dead_holders)
    held = [
        r
        for r in runs
        if r.status == "running"
        and not (r.lease_expires_at is not None and r.lease_expires_at < now)
        and r.lease_owner not in dead
    ]
    if not held:
        return
    ids = [r.id for r in held]
    shown = ", ".join(map(str, ids[:10])) + (f" and {len(ids) - 10} more" if len(ids) > 10 else "")
    holders = sorted({_holder(r.lease_owner) for r in held})
    drivers = "a live driver" if len(holders) == 1 else f"{len(holders)} live drivers"
    runs_are = f"run {shown} is" if len(ids) == 1 else f"runs {shown} are"
    it, it_is = ("it", "it is") if len(holders) == 1 else ("them", "they are")
    raise InputError(
        f"{_named(experiment.name, experiment.id)}: {runs_are} held by {drivers} "
        f"({', '.join(holders[:3])}{', ...' if len(holders) > 3 else ''}); stop {it} (Ctrl-C "
        f"or SIGTERM) or wait until {it_is} done, then try again (see: evoplat status)"
    )


def _holder(owner: str | None) -> str:
    """A lease owner ``host:pid:start:place:nonce`` as a person would name it."""
    if owner is None:
        return "an unknown driver"
    parts = parse_owner(owner)
    return owner if parts is None else f"pid {parts.pid} on {parts.host}"


def _named(name: str | None, experiment_id: int) -> str:
    return (
        f"experiment {experiment_id}"
        if name is None
        else f'experiment "{name}" (id {experiment_id})'
    )


def _name_of(db: Database, experiment_id: int) -> str | None:
    """The experiment's name, read outside the failed transaction."""
    with db.read() as conn:
        return conn.execute(
            select(tables.experiments.c.name).where(tables.experiments.c.id == experiment_id)
        ).scalar()


def _name_taken(name: str, url: str) -> ExperimentExistsError:
    return ExperimentExistsError(
        f'an experiment named "{name}" already exists in {url} (choose another name)'
    )


def _deleted(conn: Connection, table: Table, column: Any, ids: list[int]) -> int:
    return int(conn.execute(delete(table).where(column.in_(ids))).rowcount)
