"""The built-in algorithms, by the name a job file's ``[algorithm] name`` uses."""

from __future__ import annotations

from evoplat._suggest import close_match
from evoplat.algorithms._age_pareto import AgePareto
from evoplat.algorithms._contract import Algorithm
from evoplat.algorithms._scaffolding_lineages import ScaffoldingLineages
from evoplat.algorithms._stochastic_pareto import StochasticPareto
from evoplat.errors import NotFoundError

ALGORITHMS: dict[str, type[Algorithm]] = {
    StochasticPareto.name: StochasticPareto,
    AgePareto.name: AgePareto,
    ScaffoldingLineages.name: ScaffoldingLineages,
}


def load_algorithm(name: str) -> type[Algorithm]:
    """The algorithm class called ``name``.

    Raises:
        NotFoundError: for an unknown name (the message lists the known ones).
    """
    try:
        return ALGORITHMS[name]
    except KeyError:
        known = ", ".join(f'"{n}"' for n in sorted(ALGORITHMS))
        likely = close_match(name, ALGORITHMS)
        hint = f'did you mean "{likely}"? ' if likely else ""
        raise NotFoundError(f'unknown algorithm "{name}" ({hint}known: {known})') from None
