"""Leases: claiming runs (and taking over those of dead or hung drivers), renewing, giving
back and finishing them. Postgres claims use ``FOR UPDATE SKIP LOCKED``; SQLite's are serialised
by ``BEGIN IMMEDIATE``. Lease times are the database's clock (see :meth:`Database.clock`)."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from sqlalchemy import ColumnElement, Connection, and_, func, or_, select, text, update

from evoplat._process import tag_of_owner
from evoplat.errors import LeaseLostError
from evoplat.records import RunRecord
from evoplat.store import _tables as tables
from evoplat.store._database import Database
from evoplat.store._reader import SnapshotReader
from evoplat.store._session import session_name

log = logging.getLogger(__name__)


class Leases:
    """The lease operations on one database. Each call is one transaction; the callers (the
    store) try them again when a Postgres connection is lost, which each is safe for."""

    def __init__(self, db: Database):
        self._db = db

    def claim(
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

        return self._db.retry(claim)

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
        with self._db.write() as conn:
            now = self._db.now(conn)
            conds: list[ColumnElement[bool]] = (
                [tables.runs.c.status.in_(list(statuses))] if statuses else []
            )
            if expired:
                conds.append(
                    and_(tables.runs.c.status == "running", tables.runs.c.lease_expires_at < now)
                )
            if takeover:
                conds.append(
                    and_(tables.runs.c.status == "running", tables.runs.c.lease_owner.in_(takeover))
                )
            if tried:
                conds.append(
                    and_(
                        tables.runs.c.status == "running",
                        tables.runs.c.lease_owner == owner,
                        tables.runs.c.heartbeat_at.in_(tried),
                    )
                )
            tried.append(now)
            query = (
                select(tables.runs.c.id).where(or_(*conds)).order_by(tables.runs.c.id).limit(limit)
            )
            if experiment_id is not None:
                query = query.where(tables.runs.c.experiment_id == experiment_id)
            if not self._db.is_sqlite:
                query = query.with_for_update(skip_locked=True)
            ids = list(conn.execute(query).scalars())
            if expired and not self._db.is_sqlite and len(ids) < limit:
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
            before = {r.id: r for r in SnapshotReader(conn).runs_by_ids(ids)}
            conn.execute(
                update(tables.runs)
                .where(tables.runs.c.id.in_(ids))
                .values(
                    status="running",
                    lease_owner=owner,
                    lease_expires_at=now + lease_seconds,
                    heartbeat_at=now,
                    started_at=func.coalesce(tables.runs.c.started_at, now),
                    error=None,
                )
            )
            return [
                replace(run, claimed_from=claim_fields(before[run.id]))
                for run in SnapshotReader(conn).runs_by_ids(ids)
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
        query = select(tables.runs.c.id, tables.runs.c.lease_owner).where(
            tables.runs.c.status == "running", tables.runs.c.lease_expires_at < now
        )
        if experiment_id is not None:
            query = query.where(tables.runs.c.experiment_id == experiment_id)
        stuck = [
            (run_id, holder)
            for run_id, holder in conn.execute(query)
            if run_id not in claimed and holder
        ]
        freed: set[int] = set()
        for holder in sorted({holder for _, holder in stuck}):
            tag = session_name(tag_of_owner(holder))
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

    def undo(self, owner: str, run: RunRecord) -> None:
        if run.claimed_from is None:
            raise ValueError(f"run {run.id}: not a record returned by claim_runs")
        with self._db.write() as conn:
            conn.execute(
                update(tables.runs)
                .where(
                    tables.runs.c.id == run.id,
                    tables.runs.c.lease_owner == owner,
                    tables.runs.c.status == "running",
                )
                .values(**run.claimed_from)
            )

    def renew(self, owner: str, run_ids: Sequence[int], lease_seconds: float) -> set[int]:
        if not run_ids:
            return set()
        held = and_(
            tables.runs.c.id.in_(list(run_ids)),
            tables.runs.c.lease_owner == owner,
            tables.runs.c.status == "running",
        )
        with self._db.write() as conn:
            now = self._db.now(conn)
            conn.execute(
                update(tables.runs)
                .where(held)
                .values(lease_expires_at=now + lease_seconds, heartbeat_at=now)
            )
            return set(conn.execute(select(tables.runs.c.id).where(held)).scalars())

    def problem(self, owner: str, run_id: int, generation: int) -> LeaseLostError | None:
        """Why ``owner`` may not write ``generation`` of the run (``None``: it may)."""
        return lease_problem_of(self.row(run_id), owner, run_id, generation)

    def row(self, run_id: int) -> Any:
        """The run's status, lease owner and recorded generation (``None``: no such run)."""
        with self._db.read() as conn:
            return conn.execute(
                select(
                    tables.runs.c.status, tables.runs.c.lease_owner, tables.runs.c.generation
                ).where(tables.runs.c.id == run_id)
            ).first()

    def set_final(self, owner: str, run_id: int, status: str, error: str | None) -> None:
        now = time.time()
        with self._db.write() as conn:
            conn.execute(
                update(tables.runs)
                .where(tables.runs.c.id == run_id, tables.runs.c.lease_owner == owner)
                .values(
                    status=status,
                    lease_owner=None,
                    lease_expires_at=None,
                    finished_at=now,
                    error=error,
                )
            )

    def release(self, owner: str, run_ids: Sequence[int], status: str) -> None:
        if not run_ids:
            return
        with self._db.write() as conn:
            conn.execute(
                update(tables.runs)
                .where(
                    tables.runs.c.id.in_(list(run_ids)),
                    tables.runs.c.lease_owner == owner,
                    tables.runs.c.status == "running",
                )
                .values(status=status, lease_owner=None, lease_expires_at=None)
            )


def lease_problem_of(row: Any, owner: str, run_id: int, generation: int) -> LeaseLostError | None:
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


def claim_fields(run: RunRecord) -> dict[str, Any]:
    """The columns a claim changes, as they are in ``run``."""
    return {
        "status": run.status,
        "lease_owner": run.lease_owner,
        "lease_expires_at": run.lease_expires_at,
        "heartbeat_at": run.heartbeat_at,
        "started_at": run.started_at,
        "error": run.error,
    }
