"""Records out of plain rows, importing no SQLAlchemy: what the SQL store's reader
(:mod:`._reader`) and the listing reader (:mod:`._listing`) share, so that both give the same
records from the same columns."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from evoplat.errors import NotFoundError
from evoplat.records import ExperimentRecord, RunRecord

_R = TypeVar("_R")


def loads(value: str | None) -> Any:
    """A stored JSON value (``None`` stays ``None``)."""
    return None if value is None else json.loads(value)


MAX_ROW_ID = 2**63 - 1


def is_row_id(value: int) -> bool:
    """Whether ``value`` can be an id in the database (a signed 64-bit integer): a larger one
    names nothing, and SQLite refuses to even compare with it."""
    return 0 <= value <= MAX_ROW_ID


MAX_GENERATION_NUMBER = 2**31 - 1
"""The largest generation number a database holds (a 32-bit column: the limits allow 10^7)."""


def is_generation_number(value: int) -> bool:
    """Whether ``value`` can be a generation number in the database: a larger one names
    nothing, and Postgres refuses to compare the column with it ("integer out of range")."""
    return 0 <= value <= MAX_GENERATION_NUMBER


def find_experiment(
    ref: str | int,
    by_id: Callable[[int], _R | None],
    by_name: Callable[[str], _R | None],
) -> _R:
    """The experiment ``ref`` names: an id (ASCII digits that fit the column) first, then a
    name (a name may be digits too; ``"²"`` is a name), looked up with ``by_id`` and
    ``by_name``.

    Raises:
        NotFoundError: neither finds one.
    """
    digits = isinstance(ref, str) and ref.isascii() and ref.isdigit()
    as_id = int(ref) if isinstance(ref, int) or digits else None
    found = None
    if as_id is not None and is_row_id(as_id):
        found = by_id(as_id)
    if found is None and isinstance(ref, str):
        found = by_name(ref)
    if found is None:
        raise NotFoundError(f"no experiment {ref!r} (see: evoplat status)")
    return found


def experiment_of_row(row: Mapping[Any, Any], run_counts: dict[str, int]) -> ExperimentRecord:
    """An experiment from its row (the ``experiments`` table's columns, by name) and its runs
    by status."""
    return ExperimentRecord(
        id=row["id"],
        name=row["name"],
        spec=loads(row["spec"]),
        job_file=row["job_file"],
        code_version=row["code_version"],
        seed=row["seed"],
        created_at=row["created_at"],
        run_counts=run_counts,
    )


def run_of_row(row: Mapping[Any, Any]) -> RunRecord:
    """A run from its row (the ``runs`` table's columns, by name) with its experiment's name
    (``experiment_name``) and its last generation's summary (``summary``, ``None`` before
    generation 0)."""
    return RunRecord(
        id=row["id"],
        experiment_id=row["experiment_id"],
        experiment=row["experiment_name"],
        point_index=row["point_index"],
        replicate=row["replicate"],
        seed=row["seed"],
        params=loads(row["params"]),
        point=loads(row["point"]),
        status=row["status"],
        generation=row["generation"],
        generations=row["generations"],
        lease_owner=row["lease_owner"],
        lease_expires_at=row["lease_expires_at"],
        heartbeat_at=row["heartbeat_at"],
        started_at=row["started_at"],
        finished_at=row["finished_at"],
        error=row["error"],
        summary=loads(row["summary"]),
    )
