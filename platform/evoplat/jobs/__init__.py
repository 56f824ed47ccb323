"""Job files: parsing, validation, ``--set`` overrides and sweep expansion."""

from __future__ import annotations

from evoplat.jobs._expand import derive_seed, expand, grid_points, resolve_point
from evoplat.jobs._nesting import MAX_NESTING, TOO_DEEP, too_deep
from evoplat.jobs._overrides import apply_overrides, parse_value
from evoplat.jobs._resolved import ResolvedRun
from evoplat.jobs._spec import (
    EXECUTION_PARAMS,
    EXPERIMENT_PARAMS,
    MAX_GENERATIONS,
    MAX_GRID_POINTS,
    MAX_REPLICATES,
    MAX_RUNS,
    ExecutionSettings,
    JobSpec,
    load_job,
    parse_job,
    validate_document,
)

__all__ = [
    "EXECUTION_PARAMS",
    "EXPERIMENT_PARAMS",
    "MAX_GENERATIONS",
    "MAX_GRID_POINTS",
    "MAX_NESTING",
    "MAX_REPLICATES",
    "MAX_RUNS",
    "TOO_DEEP",
    "ExecutionSettings",
    "JobSpec",
    "ResolvedRun",
    "apply_overrides",
    "derive_seed",
    "expand",
    "grid_points",
    "load_job",
    "parse_job",
    "parse_value",
    "resolve_point",
    "too_deep",
    "validate_document",
]
