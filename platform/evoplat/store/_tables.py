"""The tables as SQLAlchemy Core handles, and what every part of the store reads values with."""

from __future__ import annotations

import json
from typing import Any, cast

from sqlalchemy import Table

from evoplat.store._models import (
    CheckpointRow,
    EvaluationFailure,
    Experiment,
    Generation,
    Genome,
    Lineage,
    Run,
)

experiments = cast(Table, Experiment.__table__)
runs = cast(Table, Run.__table__)
genomes = cast(Table, Genome.__table__)
generations = cast(Table, Generation.__table__)
checkpoints = cast(Table, CheckpointRow.__table__)
failures = cast(Table, EvaluationFailure.__table__)
lineages = cast(Table, Lineage.__table__)


def loads(value: str | None) -> Any:
    """A stored JSON value (``None`` stays ``None``)."""
    return None if value is None else json.loads(value)


MAX_ROW_ID = 2**63 - 1


def is_row_id(value: int) -> bool:
    """Whether ``value`` can be an id in the database (a signed 64-bit integer): a larger one
    names nothing, and SQLite refuses to even compare with it."""
    return 0 <= value <= MAX_ROW_ID
