"""The stochastic Pareto front algorithm (spec: arrowbot.md "Selection", replay §3).

Two minimised objectives f0, f1 (by default the family's, e.g. Arrowbot's error and connection
cost; a ``max`` metric is negated). Each generation: the front survives unchanged, children of
parents drawn uniformly from the front fill the population, only children are evaluated, the
population is stable-sorted worst first by f0, and the next front is computed:

* ``a`` is dominated by ``b`` under the two-objective rule if ``f0a > f0b and f1a >= f1b``, or
  ``f0a == f0b and f1a > f1b``, or on a full tie if ``a`` is older (smaller local id);
* under the single-objective rule if ``f0a > f0b``, or (``tie_break = "id"``) ``f0a == f0b`` and
  ``a`` is older. ``tie_break = "none"`` is the 2015 GRN rule (no tie-break);
* ``p_cc == 1``: the two-objective rule for every pair, no draws. Otherwise one uniform draw per
  ordered pair in population order: above ``p_cc`` the single-objective rule, else the
  two-objective one. An empty front repeats the whole comparison with f1 = 0 (the original's
  behaviour; it yields the best genome by f0, newest on ties).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from evoplat.algorithms._contract import MAX_POPULATION, Algorithm, Individual, Outcome
from evoplat.algorithms._objectives import find_metric, rounded
from evoplat.algorithms._streams import LegacyStream, Stream, make_stream, restore_stream
from evoplat.errors import ParamError
from evoplat.families import Family, Metrics, ParamSpec, resolve_params


class StochasticPareto(Algorithm):
    """Stochastic Pareto front selection with connection-cost probability ``p_cc``."""

    name: ClassVar[str] = "stochastic-pareto"
    legacy_rng: ClassVar[bool] = True
    _metric_objectives: ClassVar[int] = 2  # objectives that are metrics (P&TSM: only the first)
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec("population", "int", 50, "population size", minimum=2, maximum=MAX_POPULATION),
        ParamSpec(
            "p_cc",
            "float",
            1.0,
            "P_CC: probability that a comparison uses both objectives",
            minimum=0.0,
            maximum=1.0,
        ),
        ParamSpec(
            "objectives",
            "str_list",
            None,
            "two metric names, most important first (default: the family's)",
            nullable=True,
        ),
        ParamSpec(
            "tie_break",
            "str",
            "id",
            'single-objective ties: "id" (older is dominated) or "none" (the 2015 rule)',
            choices=("id", "none"),
        ),
        ParamSpec(
            "population_order",
            "str",
            None,
            "children-first (the 2018 server) or front-first (the 2015 server): the order "
            "before the stable sort, which decides ties (default: the family's)",
            choices=("children-first", "front-first"),
            nullable=True,
        ),
    )

    @classmethod
    def resolve(cls, raw: Mapping[str, Any], family: Family[Any]) -> dict[str, Any]:
        params = resolve_params(cls.params, raw)
        objectives = params["objectives"] or list(family.objectives[:2])
        if len(objectives) != 2:
            raise ParamError("objectives", "exactly two metric names", objectives)
        for name in objectives:
            spec = find_metric(family, name)
            if spec is None or spec.goal is None:
                usable = ", ".join(m.name for m in family.metrics if m.goal is not None)
                raise ParamError(
                    "objectives",
                    f"metrics of family {family.name} that can be objectives ({usable})",
                    objectives,
                )
        params["objectives"] = objectives
        if params["population_order"] is None:
            params["population_order"] = family.population_order
        return params

    def __init__(
        self,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        stream: Stream,
    ):
        self._family = family
        self._fparams = family_params
        self._size: int = params["population"]
        self._p_cc: float = params["p_cc"]
        self._id_ties = params["tie_break"] == "id"
        specs = [family.metric(name) for name in params["objectives"][: self._metric_objectives]]
        self._objectives = specs
        self._formats = [family.selection_format(s.name, family_params) for s in specs]
        self._front_first = params["population_order"] == "front-first"
        self._rng = stream
        # evs-legacy numbers genomes as the original server did (its ids break ties).
        self._legacy_ids = isinstance(stream, LegacyStream)
        self._generation = 0
        self._next_id = 0
        self._next_local = 0
        self._front: list[Individual] = []
        self._pending: list[Individual] = []
        self._selection: dict[int, tuple[float, float]] = {}  # genome id -> (f0, f1)

    @classmethod
    def create(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        *,
        seed: int,
        rng: str,
    ) -> StochasticPareto:
        return cls(family, family_params, params, make_stream(rng, seed))

    @classmethod
    def restore(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        state: Mapping[str, Any],
        members: Sequence[Individual],
    ) -> StochasticPareto:
        algo = cls(family, family_params, params, restore_stream(state["rng"]))
        algo._generation = state["generation"]
        algo._next_id = state["next_genome_id"]
        algo._next_local = state["next_local_id"]
        by_id = {m.genome_id: m for m in members}
        algo._front = [by_id[i] for i in state["front"]]
        return algo

    @staticmethod
    def required_members(state: Mapping[str, Any]) -> list[int]:
        return list(state["front"])

    @property
    def generation(self) -> int:
        return self._generation

    def state(self) -> dict[str, Any]:
        return {
            "generation": self._generation,
            "next_genome_id": self._next_id,
            "next_local_id": self._next_local,
            "front": [m.genome_id for m in self._front],
            "rng": self._rng.state(),
        }

    # -- one generation ----------------------------------------------------------------------

    def ask(self) -> list[Individual]:
        g = self._generation
        family, fparams, rng = self._family, self._fparams, self._rng
        made: list[Individual] = []
        if g == 0:
            for _ in range(self._size):
                genome, operator = family.initial(rng, fparams)
                gid, local = self._take_ids(operator)
                made.append(Individual(gid, local, None, gid, 0, operator, genome))
        else:
            front = self._front
            while len(made) + len(front) < self._size:
                parent = front[rng.below(len(front))]
                genome, operator = family.mutate(parent.genome, rng, fparams)
                gid, local = self._take_ids(operator)
                made.append(
                    Individual(gid, local, parent.genome_id, parent.lineage_id, g, operator, genome)
                )
        self._pending = made
        return list(made)

    def tell(self, metrics: Sequence[Metrics]) -> Outcome:
        if len(metrics) != len(self._pending):
            raise ValueError(f"tell() got {len(metrics)} results for {len(self._pending)} genomes")
        new = tuple(_evaluated(ind, m) for ind, m in zip(self._pending, metrics, strict=True))
        self._pending = []
        population = self._front + list(new) if self._front_first else list(new) + self._front
        f0, f1 = self._objective_values(population)
        order = sorted(range(len(population)), key=lambda i: -f0[i])  # stable: worst first
        population = [population[i] for i in order]
        f0, f1 = f0[order], f1[order]
        ids = np.array([m.local_id for m in population], dtype=np.int64)
        front_mask = self._front_mask(f0, f1, ids)
        front = [m for m, keep in zip(population, front_mask.tolist(), strict=True) if keep]
        best = population[-1]
        summary = {f"best_{name}": value for name, value in (best.metrics or {}).items()}
        summary.update(
            self._family.summarize([m.genome for m in front], self._fparams, best=best.genome)
        )
        outcome = Outcome(
            generation=self._generation,
            new=new,
            population=tuple(m.genome_id for m in population),
            front=tuple(m.genome_id for m in front),
            best_id=best.genome_id,
            summary=summary,
        )
        self._front = front
        kept = self._selection
        self._selection = {m.genome_id: kept[m.genome_id] for m in front if m.genome_id in kept}
        self._generation += 1
        self._rng.boundary()
        return outcome

    # -- helpers -----------------------------------------------------------------------------

    def _take_ids(self, operator: str) -> tuple[int, int]:
        """(genome id, local id) for a genome made by ``operator``."""
        gid = self._next_id
        self._next_id += 1
        if not self._legacy_ids:
            self._next_local = self._next_id
            return gid, gid
        used, own = self._family.legacy_ids(operator)
        local = self._next_local + own
        self._next_local += used
        return gid, local

    def _objective_values(self, population: Sequence[Individual]) -> tuple[np.ndarray, np.ndarray]:
        """Minimised selection values (f0, f1), computed once per genome."""
        cache = self._selection
        values = []
        for m in population:
            pair = cache.get(m.genome_id)
            if pair is None:
                metrics = m.metrics or {}
                (a, b), (fa, fb) = self._objectives, self._formats
                pair = (
                    (-1.0 if a.goal == "max" else 1.0) * rounded(metrics[a.name], fa),
                    (-1.0 if b.goal == "max" else 1.0) * rounded(metrics[b.name], fb),
                )
                cache[m.genome_id] = pair
            values.append(pair)
        both = np.array(values, dtype=np.float64).reshape(len(values), 2)
        return both[:, 0].copy(), both[:, 1].copy()

    def _front_mask(self, f0: np.ndarray, f1: np.ndarray, ids: np.ndarray) -> np.ndarray:
        mask = self._compare(f0, f1, ids)
        if not mask.any():
            mask = self._compare(f0, np.zeros_like(f1), ids)
        return mask

    def _compare(self, f0: np.ndarray, f1: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Not-dominated mask; ``D[i, j]`` is "i is dominated by j"."""
        n = f0.shape[0]
        gt = f0[:, None] > f0[None, :]
        eq = f0[:, None] == f0[None, :]
        older = ids[:, None] < ids[None, :]
        two = (gt & (f1[:, None] >= f1[None, :])) | (
            eq & ((f1[:, None] > f1[None, :]) | ((f1[:, None] == f1[None, :]) & older))
        )
        if self._p_cc >= 1.0:
            dominated = two
        else:
            one = gt | (eq & older) if self._id_ties else gt
            u = np.zeros((n, n))
            if n > 1:
                # One draw per ordered pair (i, j), i != j, in row-major order.
                off = ~np.eye(n, dtype=bool)
                u[off] = self._rng.uniforms(n * (n - 1))
            dominated = np.where(u > self._p_cc, one, two)
        np.fill_diagonal(dominated, False)
        mask: np.ndarray = ~dominated.any(axis=1)
        return mask


def _evaluated(individual: Individual, metrics: Metrics) -> Individual:
    return Individual(
        individual.genome_id,
        individual.local_id,
        individual.parent_id,
        individual.lineage_id,
        individual.birth_generation,
        individual.operator,
        individual.genome,
        dict(metrics),
    )
