"""P&TSM: Pareto selection on performance and time since mutation (spec: grn.md, the 2015
server's "afpo2"; grn-replay.md).

Deterministic Pareto front on (f0, age): f0 the first objective (default: the family's first,
e.g. -fitness), age the number of generations since the genome was made by a mutation; full
ties are broken by id (the older is dominated). The front survives, children of parents drawn
uniformly from it fill the population (a child's age is 0), the population is stable-sorted
worst first, and then every genome's age increases by 1 (not after the initial population).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from evoplat.algorithms._contract import MAX_POPULATION, Individual, Outcome
from evoplat.algorithms._objectives import find_metric, rounded
from evoplat.algorithms._stochastic_pareto import StochasticPareto
from evoplat.errors import ParamError
from evoplat.families import Family, Metrics, ParamSpec, resolve_params


class AgePareto(StochasticPareto):
    """Performance and time-since-mutation Pareto optimisation."""

    name: ClassVar[str] = "age-pareto"
    legacy_rng: ClassVar[bool] = True
    _metric_objectives: ClassVar[int] = 1
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec("population", "int", 100, "population size", minimum=2, maximum=MAX_POPULATION),
        ParamSpec(
            "objective",
            "str",
            None,
            "the performance metric (default: the family's first objective)",
            nullable=True,
        ),
        ParamSpec(
            "population_order",
            "str",
            None,
            "children-first or front-first: the order before the stable sort (default: the "
            "family's)",
            choices=("children-first", "front-first"),
            nullable=True,
        ),
    )

    @classmethod
    def resolve(cls, raw: Mapping[str, Any], family: Family[Any]) -> dict[str, Any]:
        params = resolve_params(cls.params, raw)
        objective = params["objective"] or family.objectives[0]
        spec = find_metric(family, objective)
        if spec is None or spec.goal is None:
            usable = ", ".join(m.name for m in family.metrics if m.goal is not None)
            raise ParamError(
                "objective", f"a metric of family {family.name} with a goal ({usable})", objective
            )
        params["objective"] = objective
        if params["population_order"] is None:
            params["population_order"] = family.population_order
        return params

    def __init__(
        self,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        stream: Any,
    ):
        settings = {
            "population": params["population"],
            "p_cc": 1.0,
            "tie_break": "id",
            "objectives": [params["objective"]],
            "population_order": params["population_order"],
        }
        super().__init__(family, family_params, settings, stream)
        self._ages: dict[int, int] = {}

    @classmethod
    def restore(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        state: Mapping[str, Any],
        members: Sequence[Individual],
    ) -> AgePareto:
        algo = super().restore(family, family_params, params, state, members)
        assert isinstance(algo, AgePareto)
        algo._ages = dict(zip(state["front"], state["ages"], strict=True))
        return algo

    def state(self) -> dict[str, Any]:
        state = super().state()
        state["ages"] = [self._ages[m.genome_id] for m in self._front]
        return state

    def tell(self, metrics: Sequence[Metrics]) -> Outcome:
        if self._generation == 0:
            self._ages = {m.genome_id: 0 for m in self._pending}
        else:
            # Everyone in the new population gets one generation older: children (age 0)
            # become 1, the surviving front one more.
            self._ages = {m.genome_id: self._ages[m.genome_id] + 1 for m in self._front}
            self._ages.update((m.genome_id, 1) for m in self._pending)
        outcome = super().tell(metrics)
        self._ages = {m.genome_id: self._ages[m.genome_id] for m in self._front}
        outcome.summary["front_mean_age"] = float(np.mean(list(self._ages.values())))
        return outcome

    def _objective_values(self, population: Sequence[Individual]) -> tuple[np.ndarray, np.ndarray]:
        (spec,), (fmt,) = self._objectives, self._formats
        sign = -1.0 if spec.goal == "max" else 1.0
        f0 = np.array(
            [sign * rounded((m.metrics or {})[spec.name], fmt) for m in population],
            dtype=np.float64,
        )
        f1 = np.array([self._ages[m.genome_id] for m in population], dtype=np.float64)
        return f0, f1
