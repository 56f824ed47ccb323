"""The tables as SQLAlchemy Core handles, and what every part of the store reads values with."""

from __future__ import annotations

from evoplat.store._models import (
    checkpoints,
    experiments,
    failures,
    generations,
    genomes,
    lineages,
    runs,
)
from evoplat.store._rows import is_row_id, loads

# loads and is_row_id live in _rows, which imports no SQLAlchemy (the listing reader uses them).

__all__ = [
    "checkpoints",
    "experiments",
    "failures",
    "generations",
    "genomes",
    "is_row_id",
    "lineages",
    "loads",
    "runs",
]
