"""The hot path: one generation of one run written in one transaction, only while its writer
holds the run's lease and the generation is the next one.

It uses the DBAPI cursor directly (bound parameters throughout) because SQLAlchemy's
per-statement machinery would cost more than the writes themselves: thousands of generations a
minute across runs. The statements are the same on both backends (:func:`_hot_sql`); Postgres
sends them and the COMMIT in one round trip (psycopg's pipeline mode).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, func, select

from evoplat._faults import crash_pending, crash_point, disconnect_due
from evoplat.errors import DatabaseUnavailableError, LeaseLostError
from evoplat.records import FailureRecord, GenerationRecord, dumps, dumps_numbers
from evoplat.store import _tables as tables
from evoplat.store._database import Database
from evoplat.store._leases import Leases, lease_problem_of

log = logging.getLogger(__name__)

_PG_ROWS_PER_INSERT = 1000


@dataclass(frozen=True, slots=True)
class _Rows:
    """What one generation writes, as the statements' parameters."""

    advance: tuple[Any, ...]
    genomes: list[tuple[Any, ...]]
    generation: tuple[Any, ...]
    checkpoint: tuple[Any, ...]
    failures: list[tuple[Any, ...]]
    lineages: list[tuple[Any, ...]]


class GenerationWriter:
    """Writes generations (and failures outside them) to one database."""

    def __init__(self, db: Database, leases: Leases):
        self._db = db
        self._leases = leases
        self._sql = _hot_sql_sqlite() if db.is_sqlite else _hot_sql_postgres()

    def record(self, owner: str, record: GenerationRecord, lease_seconds: float) -> None:
        """:meth:`Store.record_generation`, tried again on Postgres while its connection is
        lost; a write whose COMMIT landed unseen counts as written."""
        if self._db.is_sqlite:
            self._write(owner, record, lease_seconds)
            return

        def write() -> None:
            try:
                self._write(owner, record, lease_seconds)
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

        self._db.retry(write)

    def _rows(self, owner: str, record: GenerationRecord, lease_seconds: float) -> _Rows:
        now = time.time()
        run_id, g = record.run_id, record.generation
        # SQLite's lease times are this host's; Postgres's are the server's (see clock()).
        advance: tuple[Any, ...] = (
            (g, now + lease_seconds, now, run_id, owner)
            if self._db.is_sqlite
            else (g, lease_seconds, run_id, owner)
        )
        if g > 0:
            advance += (g - 1,)
        return _Rows(
            advance=advance,
            genomes=[(run_id, *row) for row in record.genome_rows],
            generation=(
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
            ),
            checkpoint=(run_id, g, dumps(record.checkpoint)),
            failures=[
                (f.run_id, f.generation, f.genome_id, f.attempt, f.worker, f.error, now)
                for f in record.failures
            ],
            lineages=[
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
            ],
        )

    def _write_rows(self, cursor: Any, rows: _Rows) -> None:
        """Every statement of a generation after the lease-checked advance of its run."""
        self._insert_many(cursor, "genomes", rows.genomes)
        cursor.execute(self._sql["generation"], rows.generation)
        cursor.execute(self._sql["checkpoint"], rows.checkpoint)
        self._insert_many(cursor, "failure", rows.failures)
        for row in rows.lineages:  # an upsert: a lineage is written again as it ends
            cursor.execute(self._sql["lineage"], row)

    def _write(self, owner: str, record: GenerationRecord, lease_seconds: float) -> None:
        rows = self._rows(owner, record, lease_seconds)
        run_id, g = record.run_id, record.generation
        first = g == 0
        with self._db.hot_transaction() as cursor:
            if self._db.is_sqlite:
                cursor.execute(self._sql["advance_first" if first else "advance"], rows.advance)
                if cursor.rowcount != 1:
                    raise self._leases.problem(owner, run_id, g) or LeaseLostError(
                        f"run {run_id}: generation {g} was not recorded"
                    )
                self._write_rows(cursor, rows)
                crash_point("record")
                return
            # Postgres: every statement and the COMMIT in one round trip. The lease check
            # fails the transaction if it matched no row, and the rest of the pipeline is then
            # skipped. (A driver that hangs while the pipeline is under way keeps its run's row
            # locked, and the server's idle timeout does not apply to a pipeline; a claim ends
            # such a holder's sessions once its lease has expired.)
            connection = cursor.connection
            checked = self._sql["advance_first_or_fail" if first else "advance_or_fail"]
            dbapi = self._db.dbapi
            try:
                with connection.pipeline() as pipeline:
                    cursor.execute(checked, rows.advance)
                    self._write_rows(cursor, rows)
                    if crash_pending("record", kill=True):
                        pipeline.sync()  # killed once the statements ran, uncommitted
                    crash_point("record")  # (stopped: the statements sent, row locked)
                    cursor.execute("COMMIT")
                    if disconnect_due("record"):
                        pipeline.sync()  # committed; then the session ends, unread
                        cursor.execute("SELECT pg_terminate_backend(pg_backend_pid())")
            except dbapi.Error as exc:
                if connection.broken or isinstance(exc, dbapi.OperationalError):
                    # The connection was lost, perhaps after the COMMIT landed: not a lease
                    # problem (record() finds out what was written).
                    raise
                # The lease check (or an insert of a generation that is not ours to write,
                # e.g. a duplicate) failed: report the lease or sequence problem.
                with suppress(dbapi.Error):
                    connection.rollback()
                problem = self._leases.problem(owner, run_id, g)
                if problem is not None:
                    raise problem from None
                raise

    def _insert_many(self, cursor: Any, table: str, rows: list[tuple[Any, ...]]) -> None:
        if not rows:
            return
        if self._db.is_sqlite:  # sqlite3's executemany is a C loop: already fast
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
        row = self._leases.row(run_id)
        held = row is not None and row.lease_owner == owner and row.status == "running"
        if held and row.generation == generation:
            return False
        problem = lease_problem_of(row, owner, run_id, generation)
        if problem is not None:
            raise problem from None
        return True

    def failures(self, failures: Sequence[FailureRecord]) -> None:
        if not failures:
            return
        now = time.time()
        first = failures[0]
        tried = False

        def insert() -> None:
            nonlocal tried
            with self._db.write() as conn:
                if (
                    tried
                    and conn.execute(
                        select(func.count()).where(
                            tables.failures.c.run_id == first.run_id,
                            tables.failures.c.attempt == first.attempt,
                            tables.failures.c.created_at == now,
                        )
                    ).scalar_one()
                ):
                    return  # the lost attempt's commit landed
                tried = True
                self._insert_failures(conn, failures, now)

        self._db.retry(insert)

    def _insert_failures(
        self, conn: Connection, failures: Sequence[FailureRecord], now: float
    ) -> None:
        conn.execute(
            tables.failures.insert(),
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


def _id_list(ids: Sequence[int]) -> str:
    return "[" + ",".join(map(str, ids)) + "]"


def _or_fail(update: str) -> str:
    """``update`` as a statement that raises unless it changed exactly one row."""
    return f"WITH advanced AS ({update} RETURNING 1) SELECT 1 / (SELECT count(*) FROM advanced)"


def _hot_sql_sqlite() -> dict[str, str]:
    """The statements of :class:`GenerationWriter` for SQLite: the lease times are
    parameters (this host's clock)."""
    advance = (
        "UPDATE runs SET generation = ?, lease_expires_at = ?, heartbeat_at = ? "
        "WHERE id = ? AND lease_owner = ? AND status = 'running' AND "
    )
    return _hot_sql("?", advance)


def _hot_sql_postgres() -> dict[str, str]:
    """The statements of :class:`GenerationWriter` for Postgres: the lease times are
    the server's clock (the parameter is the lease's length)."""
    clock = "date_part('epoch', clock_timestamp())"
    advance = (
        f"UPDATE runs SET generation = %s, lease_expires_at = {clock} + %s, "
        f"heartbeat_at = {clock} WHERE id = %s AND lease_owner = %s AND status = 'running' AND "
    )
    return _hot_sql("%s", advance)


def _hot_sql(p: str, advance: str) -> dict[str, str]:
    """The statements of :class:`GenerationWriter`, with placeholder ``p``; ``advance``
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
