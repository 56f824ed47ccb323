"""Selection schemes as ask/tell algorithms with explicit state, and the random streams they own."""

from __future__ import annotations

from evoplat.algorithms._age_pareto import AgePareto
from evoplat.algorithms._contract import MAX_POPULATION, Algorithm, Individual, Outcome
from evoplat.algorithms._registry import ALGORITHMS, load_algorithm
from evoplat.algorithms._scaffolding_lineages import ScaffoldingLineages
from evoplat.algorithms._stochastic_pareto import StochasticPareto
from evoplat.algorithms._streams import (
    RNG_MODES,
    DefaultStream,
    LegacyStream,
    Stream,
    make_stream,
    restore_stream,
)

__all__ = [
    "ALGORITHMS",
    "MAX_POPULATION",
    "RNG_MODES",
    "AgePareto",
    "Algorithm",
    "DefaultStream",
    "Individual",
    "LegacyStream",
    "Outcome",
    "ScaffoldingLineages",
    "StochasticPareto",
    "Stream",
    "load_algorithm",
    "make_stream",
    "restore_stream",
]
