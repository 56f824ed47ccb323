"""The family contract: what a genome family implements, and how the platform finds one.

This is the only part of evoplat that ``evoplat_workers`` may import.
"""

from __future__ import annotations

from evoplat.errors import EvaluationError, EvoplatError, GenomeFormatError, ParamError
from evoplat.families._contract import (
    Family,
    Metrics,
    MetricSpec,
    Params,
    RandomStream,
    Scaffolding,
    evaluate,
)
from evoplat.families._params import ParamKind, ParamSpec, resolve_params
from evoplat.families._registry import (
    ENTRY_POINT_GROUP,
    available_families,
    load_family,
)
from evoplat.families._stored import decode_stored

__all__ = [
    "ENTRY_POINT_GROUP",
    "EvaluationError",
    "EvoplatError",
    "Family",
    "GenomeFormatError",
    "MetricSpec",
    "Metrics",
    "ParamError",
    "ParamKind",
    "ParamSpec",
    "Params",
    "RandomStream",
    "Scaffolding",
    "available_families",
    "decode_stored",
    "evaluate",
    "load_family",
    "resolve_params",
]
