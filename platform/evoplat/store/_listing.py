"""The listing reader: the experiments, their runs and the clock leases are judged by (what
``evoplat status`` shows), read with the database's own driver - the standard library's
``sqlite3``, or psycopg - in one read-only snapshot transaction, without SQLAlchemy, whose
import alone takes longer than the whole listing of a small database.

It gives the records the SQL store gives (``experiments()``, ``experiment(ref)``,
``runs(experiment_id)``, ``clock()``), converted by the same functions (:mod:`._rows`), and
refuses what a read-only :func:`~evoplat.store.open_store` refuses, with the same messages:
the same checks of a SQLite path (:mod:`._sqlite_files`), of the schema revision
(:mod:`._revision`) and the same Postgres session and retries (:mod:`._session`). A URL that
cannot be taken apart without SQLAlchemy (see :func:`~evoplat.store._url.plain_url`) is read
through the SQL store itself. tests/store/test_listing.py compares both, records and errors.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Sequence
from contextlib import closing
from dataclasses import dataclass
from typing import Any

from evoplat.errors import DatabaseUnavailableError, SchemaMismatchError, StoreError
from evoplat.records import ExperimentRecord, RunRecord
from evoplat.store._errors import first_line
from evoplat.store._revision import mismatch_message, schema_state_of
from evoplat.store._rows import experiment_of_row, find_experiment, run_of_row
from evoplat.store._session import (
    CONNECT_TIMEOUT,
    RETRY_SECONDS,
    check_clock_skew,
    retry_lost,
    session_name,
)
from evoplat.store._sqlite_files import check_sqlite_file, sqlite_reader_uri
from evoplat.store._url import PlainUrl, mask_url, plain_url


@dataclass(frozen=True)
class Listing:
    """What :func:`read_listing` read, in one snapshot.

    Attributes:
        url: the database's URL, its password masked (what ``SqlStore.url`` is).
        experiments: every experiment in id order, or the one asked for.
        runs: each of those experiments' runs in id order, by experiment id.
        clock: now by the clock leases are judged by (the Postgres server's; this host's for
            SQLite), read after the runs.
    """

    url: str
    experiments: list[ExperimentRecord]
    runs: dict[int, list[RunRecord]]
    clock: float


def read_listing(db: str | None = None, experiment: str | int | None = None) -> Listing:
    """The experiments of the database ``db`` (see :func:`~evoplat.store.resolve_url`), or
    only ``experiment`` (a name or an id), with their runs, read without writing anything.

    Raises:
        InputError: ``db`` is not a database URL evoplat takes, or a directory.
        NotFoundError: no SQLite file at the path, or no such experiment.
        DatabaseUnavailableError: the database cannot be opened or reached.
        SchemaMismatchError: the database is at another schema revision, or has none.
        StoreError: the database refused a query.
    """
    plain = plain_url(db)
    if plain is None:
        return _through_store(db, experiment)
    shown = mask_url(plain.url)
    if plain.sqlite_path is not None:
        check_sqlite_file(plain.sqlite_path, must_exist=True)
        uri = sqlite_reader_uri(plain.sqlite_path, shown)
        return _read_sqlite(uri, shown, experiment)
    return _read_postgres(plain, shown, experiment)


def _through_store(db: str | None, experiment: str | int | None) -> Listing:
    from evoplat.store._sql import open_store

    store = open_store(db, read_only=True)
    try:
        with store.snapshot() as reader:
            exps = reader.experiments() if experiment is None else [reader.experiment(experiment)]
            runs = {e.id: reader.runs(e.id) for e in exps}
        return Listing(store.url, exps, runs, store.clock())
    finally:
        store.close()


Query = Callable[[str, Sequence[object]], list[tuple[Any, ...]]]
"""Runs the statement of that name (see :data:`_SQLITE`) in the snapshot; returns its rows."""

# Every statement is a constant (tests/test_safety.py scans for SQL built from values), its
# columns spelled out; tests/store/test_listing.py checks them against the tables.

_EXPERIMENT_COLUMNS = "id, name, spec, job_file, code_version, seed, created_at"
_RUN_COLUMNS = (
    "r.id, r.experiment_id, r.point_index, r.replicate, r.seed, r.params, r.point, r.status, "
    "r.generation, r.generations, r.lease_owner, r.lease_expires_at, r.heartbeat_at, "
    "r.started_at, r.finished_at, r.error, r.created_at"
)
EXPERIMENT_NAMES = tuple(_EXPERIMENT_COLUMNS.split(", "))
"""The names of the columns an experiment is read with."""
RUN_NAMES = (
    *(column.removeprefix("r.") for column in _RUN_COLUMNS.split(", ")),
    "experiment_name",
    "summary",
)
"""The names of the columns a run is read with (its own, its experiment's name, its last
generation's summary)."""

_RUNS = (
    f"SELECT {_RUN_COLUMNS}, e.name, g.summary FROM runs r "
    "JOIN experiments e ON e.id = r.experiment_id "
    "LEFT OUTER JOIN generations g ON g.run_id = r.id AND g.generation = r.generation"
)
_COUNTS = "SELECT experiment_id, status, count(*) FROM runs"

_SQLITE = {
    # The tables SQLAlchemy's inspector lists (get_table_names(): the default schema's, not
    # views), whose emptiness the schema check judges.
    "tables": "SELECT name FROM sqlite_master WHERE type='table' "
    "AND name NOT LIKE 'sqlite~_%' ESCAPE '~' ORDER BY name",
    "revisions": "SELECT version_num FROM alembic_version",
    "experiments": f"SELECT {_EXPERIMENT_COLUMNS} FROM experiments ORDER BY id",
    "experiment by id": f"SELECT {_EXPERIMENT_COLUMNS} FROM experiments WHERE id = ?",
    "experiment by name": f"SELECT {_EXPERIMENT_COLUMNS} FROM experiments WHERE name = ?",
    "counts": f"{_COUNTS} GROUP BY experiment_id, status",
    "counts of one": f"{_COUNTS} WHERE experiment_id = ? GROUP BY experiment_id, status",
    "runs": f"{_RUNS} ORDER BY r.id",
    "runs of one": f"{_RUNS} WHERE r.experiment_id = ? ORDER BY r.id",
}
"""The listing's statements for sqlite3 (``?`` marks a parameter)."""

_POSTGRES = {
    "tables": "SELECT c.relname FROM pg_catalog.pg_class c "
    "JOIN pg_catalog.pg_namespace n ON n.oid = c.relnamespace "
    "WHERE c.relkind IN ('r', 'p') AND c.relpersistence != 't' "
    "AND pg_catalog.pg_table_is_visible(c.oid) AND n.nspname != 'pg_catalog'",
    "revisions": "SELECT version_num FROM alembic_version",
    "experiments": f"SELECT {_EXPERIMENT_COLUMNS} FROM experiments ORDER BY id",
    "experiment by id": f"SELECT {_EXPERIMENT_COLUMNS} FROM experiments WHERE id = %s",
    "experiment by name": f"SELECT {_EXPERIMENT_COLUMNS} FROM experiments WHERE name = %s",
    "counts": f"{_COUNTS} GROUP BY experiment_id, status",
    "counts of one": f"{_COUNTS} WHERE experiment_id = %s GROUP BY experiment_id, status",
    "runs": f"{_RUNS} ORDER BY r.id",
    "runs of one": f"{_RUNS} WHERE r.experiment_id = %s ORDER BY r.id",
    # The server's clock (what _database reads leases by), in seconds since the epoch.
    "clock": "SELECT date_part('epoch', clock_timestamp())",
}
"""The same statements for psycopg (``%s`` marks a parameter), and the server's clock."""


def _read(
    query: Query, shown: str, experiment: str | int | None
) -> tuple[list[ExperimentRecord], dict[int, list[RunRecord]]]:
    """The schema check and the listing, in the caller's transaction."""
    tables = [str(name) for (name,) in query("tables", ())]
    versions: list[object] = []
    if "alembic_version" in tables:
        versions = [v for (v,) in query("revisions", ())]
    state = schema_state_of(tables, versions)
    if not state.up_to_date:
        raise SchemaMismatchError(mismatch_message(state, shown))

    def first(statement: str, value: object) -> dict[str, Any] | None:
        rows = query(statement, (value,))
        return dict(zip(EXPERIMENT_NAMES, rows[0], strict=True)) if rows else None

    if experiment is None:
        rows = [dict(zip(EXPERIMENT_NAMES, r, strict=True)) for r in query("experiments", ())]
        only: tuple[object, ...] = ()
    else:
        found = find_experiment(
            experiment,
            lambda i: first("experiment by id", i),
            lambda n: first("experiment by name", n),
        )
        rows, only = [found], (found["id"],)
    of = " of one" if only else ""
    counts: dict[int, dict[str, int]] = {row["id"]: {} for row in rows}
    for exp_id, status, n in query("counts" + of, only):
        counts[exp_id][status] = int(n)
    exps = [experiment_of_row(row, counts[row["id"]]) for row in rows]
    runs: dict[int, list[RunRecord]] = {e.id: [] for e in exps}
    for values in query("runs" + of, only):
        run = run_of_row(dict(zip(RUN_NAMES, values, strict=True)))
        runs[run.experiment_id].append(run)
    return exps, runs


def _read_sqlite(uri: str, shown: str, experiment: str | int | None) -> Listing:
    # The connection the SQL store's read-only engine opens (_database): query_only, a
    # 30 s busy timeout, evoplat's own BEGIN.
    try:
        with closing(sqlite3.connect(uri, uri=True, timeout=30.0)) as conn:
            conn.isolation_level = None
            conn.execute("PRAGMA busy_timeout = 30000")
            conn.execute("PRAGMA query_only = ON")
            conn.execute("BEGIN")

            def query(name: str, params: Sequence[object]) -> list[tuple[Any, ...]]:
                return conn.execute(_SQLITE[name], params).fetchall()

            exps, runs = _read(query, shown, experiment)
            conn.execute("COMMIT")
    except sqlite3.OperationalError as exc:
        raise DatabaseUnavailableError(f"database {shown}: {first_line(exc)}") from exc
    except sqlite3.Error as exc:
        raise StoreError(f"database {shown}: {first_line(exc)}") from exc
    return Listing(shown, exps, runs, time.time())


def _read_postgres(plain: PlainUrl, shown: str, experiment: str | int | None) -> Listing:
    import psycopg  # (a tenth of a second: only for Postgres)

    from evoplat._process import process_tag, this_process  # (psutil)

    # The session the SQL store's read-only engine opens (_database): the same connection
    # arguments, a read-only session, REPEATABLE READ snapshots.
    args: dict[str, Any] = plain.connect_args | {
        "connect_timeout": CONNECT_TIMEOUT,
        "application_name": session_name(process_tag(*this_process())),
    }
    reached = False

    def attempt() -> Listing:
        nonlocal reached
        try:
            conn = psycopg.connect(**args)
            reached = True
            try:
                conn.execute("SET default_transaction_read_only TO on")
                conn.commit()
                conn.isolation_level = psycopg.IsolationLevel.REPEATABLE_READ
                with conn.transaction():
                    cursor = conn.cursor()

                    def query(name: str, params: Sequence[object]) -> list[tuple[Any, ...]]:
                        return cursor.execute(_POSTGRES[name], params or None).fetchall()

                    exps, runs = _read(query, shown, experiment)
                    ((now,),) = query("clock", ())
            finally:
                conn.close()
        except psycopg.OperationalError as exc:
            raise DatabaseUnavailableError(f"database {shown}: {first_line(exc)}") from exc
        except psycopg.Error as exc:
            raise StoreError(f"database {shown}: {first_line(exc)}") from exc
        check_clock_skew(float(now))
        return Listing(shown, exps, runs, float(now))

    return retry_lost(attempt, reached=lambda: reached, seconds=RETRY_SECONDS)
