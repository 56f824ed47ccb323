"""Meta-evolution of scaffolding fitness functions with lineages (dissertation chapter 4; spec:
assembly.md "Meta-evolution of scaffolding").

A lineage is a set of genomes that share one coefficient vector alpha and one age. A genome's
scaffolded fitness F_S combines its metrics with its lineage's alpha (the family says how, see
:class:`~evoplat.families.Scaffolding`); the goal metric F_P (e.g. ``f_p``) is what matters.
Generation 0 is one lineage (lineage 0) of ``population`` initial genomes. Every later
generation, from the evaluated population P:

1. Elite = the Pareto front of (F_P, maximised; the lineage's age, minimised) over P; of
   genomes at the same point only the newest (largest genome id) is kept.
2. Lineages with no member in the elite are discarded (their ``ended_generation`` is set).
3. From each remaining lineage its best member by F_S (newest on ties) joins, if not already
   in. Sparsity-biased variant: the lineage's Pareto front of (F_S max, size min) joins.
4. Until the population has ``population - 1`` members: a remaining lineage uniformly, a
   parent among its members in P with probability proportional to 1 + F_S (a non-finite or
   negative weight counts 0; all zero: uniformly) - sparsity-biased: uniformly from the
   lineage's front of step 3 - and its mutated copy (controller only, same lineage) joins.
5. Every ``new_lineage_every`` generations a new lineage (age 0) joins with one genome:
   ``turning = "none"``: a random genome with random alpha; ``"smooth"``: alternately (the
   first time) a random genome with random alpha, or a genome selected as in step 4, copied
   unchanged into the new lineage with its lineage's alpha mutated; ``"abrupt"``: the same, but
   with freshly drawn alpha. In the other generations one more child as in step 4 joins.
6. Every lineage's age increases by 1; the new population is evaluated (only its new genomes).

The elite of the evaluated new population is the generation's front; its best genome is the
one with the highest F_P (then F_S, then the newest). Controls: ``coefficients = "ones"``
(the family's fixed-by-hand alpha) or ``"random-fixed"`` (drawn once, frozen) make no new
lineages. Every draw comes from the run's one random stream; the state (population ids, the
lineages with their ages and alpha, id counters, the random state) is JSON.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from evoplat.algorithms._contract import MAX_POPULATION, Algorithm, Individual, Outcome
from evoplat.algorithms._streams import Stream, make_stream, restore_stream
from evoplat.errors import ParamError
from evoplat.families import Family, Metrics, ParamSpec, Scaffolding, resolve_params
from evoplat.records import LineageRecord


class ScaffoldingLineages(Algorithm):
    """Lineages of genomes sharing scaffolding coefficients, selected on (F_P, age)."""

    name: ClassVar[str] = "scaffolding-lineages"
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec("population", "int", 100, "population size", minimum=3, maximum=MAX_POPULATION),
        ParamSpec(
            "new_lineage_every",
            "int",
            50,
            "m: a new lineage every m generations (0: never)",
            minimum=0,
        ),
        ParamSpec(
            "turning",
            "str",
            "none",
            "how a new lineage starts: none (random genome, random coefficients), smooth "
            "(alternately that, or a selected genome with its coefficients mutated), abrupt "
            "(alternately that, or a selected genome with fresh coefficients)",
            choices=("none", "smooth", "abrupt"),
        ),
        ParamSpec(
            "coefficients",
            "str",
            "evolved",
            "evolved (per lineage), ones (fixed by hand) or random-fixed (drawn once, frozen); "
            "the fixed controls make no new lineages",
            choices=("evolved", "ones", "random-fixed"),
        ),
        ParamSpec(
            "coefficient_bounds",
            "str",
            "code",
            "code: coefficient mutation unbounded (the original); text: kept in the "
            "family's range (the dissertation)",
            choices=("code", "text"),
        ),
        ParamSpec(
            "sparsity_bias",
            "bool",
            False,
            "each lineage contributes its (F_S, size) Pareto front, and parents are drawn "
            "uniformly from it",
        ),
    )

    @classmethod
    def resolve(cls, raw: Mapping[str, Any], family: Family[Any]) -> dict[str, Any]:
        params = resolve_params(cls.params, raw)
        if not family.scaffolded:
            raise ParamError(
                "name",
                f"an algorithm for family {family.name} (scaffolding-lineages needs a family "
                "with scaffolded fitness, such as assembly)",
                cls.name,
            )
        return params

    def __init__(
        self,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        stream: Stream,
    ):
        scaffolding = family.scaffolding(family_params)
        if scaffolding is None:
            raise ParamError("name", f"a family with scaffolded fitness, not {family.name}")
        self._family = family
        self._fparams = family_params
        self._scaffolding: Scaffolding = scaffolding
        self._size: int = params["population"]
        self._every: int = params["new_lineage_every"]
        self._turning: str = params["turning"]
        self._mode: str = params["coefficients"]
        self._bounded = params["coefficient_bounds"] == "text"
        self._sparsity: bool = params["sparsity_bias"]
        if self._sparsity and scaffolding.size is None:
            raise ParamError("sparsity_bias", f"false: family {family.name} has no size metric")
        self._rng = stream
        self._generation = 0
        self._next_id = 0
        self._next_lineage = 0
        self._made_lineages = 0  # lineages made by step 5, for the alternation of turning
        self._population: list[Individual] = []
        self._elite: list[int] = []
        self._lineages: dict[int, dict[str, Any]] = {}  # id -> age, coefficients, ...
        self._pending: list[Individual] = []
        self._keep: list[Individual] = []
        self._changed: list[int] = []  # lineages born or ended this generation
        self._scaffolded: dict[int, float] = {}  # genome id -> F_S

    # -- construction and state ------------------------------------------------------------

    @classmethod
    def create(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        *,
        seed: int,
        rng: str,
    ) -> ScaffoldingLineages:
        if rng != "default":
            raise ParamError("experiment.rng", f'"default" for {cls.name}', rng)
        return cls(family, family_params, params, make_stream(rng, seed))

    @classmethod
    def restore(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        state: Mapping[str, Any],
        members: Sequence[Individual],
    ) -> ScaffoldingLineages:
        algo = cls(family, family_params, params, restore_stream(state["rng"]))
        algo._generation = state["generation"]
        algo._next_id = state["next_genome_id"]
        algo._next_lineage = state["next_lineage_id"]
        algo._made_lineages = state["made_lineages"]
        by_id = {m.genome_id: m for m in members}
        algo._population = [by_id[i] for i in state["population"]]
        algo._elite = list(state["elite"])
        algo._lineages = {
            int(k): {**v, "coefficients": tuple(v["coefficients"])}
            for k, v in state["lineages"].items()
        }
        return algo

    @staticmethod
    def required_members(state: Mapping[str, Any]) -> list[int]:
        return list(state["population"])

    @property
    def generation(self) -> int:
        return self._generation

    def state(self) -> dict[str, Any]:
        return {
            "generation": self._generation,
            "next_genome_id": self._next_id,
            "next_lineage_id": self._next_lineage,
            "made_lineages": self._made_lineages,
            "population": [m.genome_id for m in self._population],
            "elite": list(self._elite),
            "lineages": {
                str(k): {**v, "coefficients": list(v["coefficients"])}
                for k, v in sorted(self._lineages.items())
            },
            "rng": self._rng.state(),
        }

    # -- one generation ----------------------------------------------------------------------

    def ask(self) -> list[Individual]:
        g = self._generation
        family, fparams, rng = self._family, self._fparams, self._rng
        self._changed = []
        made: list[Individual] = []
        if g == 0:
            lineage = self._new_lineage(self._first_coefficients(), "initial", None)
            for _ in range(self._size):
                genome, operator = family.initial(rng, fparams)
                made.append(self._individual(None, lineage, operator, genome))
            self._keep = []
            self._pending = made
            return list(made)

        population = self._population
        elite = set(self._elite)
        alive = sorted({_lineage(m) for m in population if m.genome_id in elite})
        for lid in sorted(self._lineages):
            if lid not in alive:
                self._lineages[lid]["ended"] = g
                self._changed.append(lid)
        keep = [m for m in population if m.genome_id in elite]
        kept = {m.genome_id for m in keep}
        pools: dict[int, list[Individual]] = {}
        for lid in alive:
            members = [m for m in population if m.lineage_id == lid]
            best = self._champions(members)
            pools[lid] = best if self._sparsity else members
            for m in best:
                if m.genome_id not in kept:
                    keep.append(m)
                    kept.add(m.genome_id)
        while len(keep) + len(made) < self._size - 1:
            made.append(self._child(alive, pools))
        if self._every > 0 and self._mode == "evolved" and g % self._every == 0:
            made.append(self._founder(alive, pools))
        else:
            made.append(self._child(alive, pools))
        for lid in alive:
            self._lineages[lid]["age"] += 1
        self._keep = keep
        self._pending = made
        return list(made)

    def tell(self, metrics: Sequence[Metrics]) -> Outcome:
        if len(metrics) != len(self._pending):
            raise ValueError(f"tell() got {len(metrics)} results for {len(self._pending)} genomes")
        new = tuple(
            replace(ind, metrics=dict(m)) for ind, m in zip(self._pending, metrics, strict=True)
        )
        population = self._keep + list(new)
        elite = self._elite_of(population)
        best = max(
            population,
            key=lambda m: (
                _finite(self._primary(m)),
                _finite(self._fitness(m)),
                m.genome_id,
            ),
        )
        living = sorted({_lineage(m) for m in population})
        summary: dict[str, float] = {
            f"best_{name}": value for name, value in (best.metrics or {}).items()
        }
        summary["best_f_s"] = self._fitness(best)
        summary["lineages"] = float(len(living))
        summary["elite_size"] = float(len(elite))
        summary["max_lineage_age"] = float(max(self._lineages[lid]["age"] for lid in living))
        summary.update(
            self._family.summarize(
                [m.genome for m in population if m.genome_id in set(elite)],
                self._fparams,
                best=best.genome,
            )
        )
        outcome = Outcome(
            generation=self._generation,
            new=new,
            population=tuple(m.genome_id for m in population),
            front=tuple(elite),
            best_id=best.genome_id,
            summary=summary,
            lineages=tuple(self._record(lid) for lid in sorted(set(self._changed))),
        )
        ended = [lid for lid, v in self._lineages.items() if v.get("ended") is not None]
        for lid in ended:
            del self._lineages[lid]
        self._population = population
        self._elite = list(elite)
        self._pending, self._keep, self._changed = [], [], []
        kept = self._scaffolded
        self._scaffolded = {
            m.genome_id: kept[m.genome_id] for m in population if m.genome_id in kept
        }
        self._generation += 1
        self._rng.boundary()
        return outcome

    # -- the steps -----------------------------------------------------------------------------

    def _elite_of(self, population: Sequence[Individual]) -> list[int]:
        """Step 1: ids of the (F_P max, age min) front, newest at each point, population
        order."""
        f = np.array([-_finite(self._primary(m)) for m in population], dtype=np.float64)
        age = np.array([self._age(m) for m in population], dtype=np.float64)
        ids = np.array([m.genome_id for m in population], dtype=np.int64)
        return [int(i) for i in ids[_front(f, age, ids)]]

    def _champions(self, members: Sequence[Individual]) -> list[Individual]:
        """Step 3: the lineage's best by F_S (newest on ties), or its (F_S, size) front."""
        if not self._sparsity:
            return [max(members, key=lambda m: (_finite(self._fitness(m)), m.genome_id))]
        size = self._scaffolding.size
        assert size is not None
        f = np.array([-_finite(self._fitness(m)) for m in members], dtype=np.float64)
        s = np.array([_size(m, size) for m in members], dtype=np.float64)
        ids = np.array([m.genome_id for m in members], dtype=np.int64)
        mask = _front(f, s, ids)
        return [m for m, keep in zip(members, mask.tolist(), strict=True) if keep]

    def _select(self, alive: Sequence[int], pools: Mapping[int, list[Individual]]) -> Individual:
        """Step 4's parent: a lineage uniformly, then a member by 1 + F_S (or uniformly)."""
        pool = pools[alive[self._rng.below(len(alive))]]
        if self._sparsity:
            return pool[self._rng.below(len(pool))]
        weights = [max(0.0, 1.0 + self._fitness(m)) for m in pool]
        weights = [w if math.isfinite(w) else 0.0 for w in weights]
        total = math.fsum(weights)
        if total <= 0.0:
            return pool[self._rng.below(len(pool))]
        target = self._rng.random() * total
        running = 0.0
        for member, weight in zip(pool, weights, strict=True):
            running += weight
            if target < running:
                return member
        return pool[-1]

    def _child(self, alive: Sequence[int], pools: Mapping[int, list[Individual]]) -> Individual:
        parent = self._select(alive, pools)
        genome, operator = self._family.mutate(parent.genome, self._rng, self._fparams)
        assert parent.lineage_id is not None
        return self._individual(parent, parent.lineage_id, operator, genome)

    def _founder(self, alive: Sequence[int], pools: Mapping[int, list[Individual]]) -> Individual:
        """Step 5: the first genome of a new lineage."""
        turn = self._turning != "none" and self._made_lineages % 2 == 1
        self._made_lineages += 1
        if not turn:
            coefficients = self._scaffolding.random_coefficients(self._rng)
            lineage = self._new_lineage(coefficients, "random", None)
            genome, operator = self._family.initial(self._rng, self._fparams)
            return self._individual(None, lineage, operator, genome)
        parent = self._select(alive, pools)
        assert parent.lineage_id is not None
        if self._turning == "smooth":
            old = self._lineages[parent.lineage_id]["coefficients"]
            coefficients = self._scaffolding.mutate_coefficients(old, self._rng, self._bounded)
            origin = "coefficients-mutated"
        else:
            coefficients = self._scaffolding.random_coefficients(self._rng)
            origin = "coefficients-redrawn"
        lineage = self._new_lineage(coefficients, origin, parent.lineage_id)
        return self._individual(parent, lineage, "lineage-copy", parent.genome)

    # -- bookkeeping -------------------------------------------------------------------------

    def _first_coefficients(self) -> tuple[float, ...]:
        if self._mode == "ones":
            return self._scaffolding.fixed_coefficients()
        return self._scaffolding.random_coefficients(self._rng)

    def _new_lineage(self, coefficients: tuple[float, ...], origin: str, parent: int | None) -> int:
        lid = self._next_lineage
        self._next_lineage += 1
        self._lineages[lid] = {
            "age": 0,
            "coefficients": tuple(float(c) for c in coefficients),
            "born": self._generation,
            "origin": origin,
            "parent": parent,
            "ended": None,
        }
        self._changed.append(lid)
        return lid

    def _record(self, lid: int) -> LineageRecord:
        v = self._lineages[lid]
        return LineageRecord(
            lineage_id=lid,
            born_generation=v["born"],
            origin=v["origin"],
            parent_lineage_id=v["parent"],
            data={"coefficients": list(v["coefficients"])},
            ended_generation=v["ended"],
        )

    def _individual(
        self, parent: Individual | None, lineage: int, operator: str, genome: Any
    ) -> Individual:
        gid = self._next_id
        self._next_id += 1
        parent_id = None if parent is None else parent.genome_id
        return Individual(gid, gid, parent_id, lineage, self._generation, operator, genome)

    def _age(self, member: Individual) -> int:
        assert member.lineage_id is not None
        return int(self._lineages[member.lineage_id]["age"])

    def _primary(self, member: Individual) -> float:
        return float((member.metrics or {})[self._scaffolding.primary])

    def _fitness(self, member: Individual) -> float:
        """F_S, computed once per genome: a genome's lineage, and so its coefficients, never
        change (selection asks for it once per child made)."""
        value = self._scaffolded.get(member.genome_id)
        if value is None:
            coefficients = self._lineages[_lineage(member)]["coefficients"]
            value = float(self._scaffolding.scaffolded(member.metrics or {}, coefficients))
            self._scaffolded[member.genome_id] = value
        return value


def _lineage(member: Individual) -> int:
    assert member.lineage_id is not None  # every genome of this algorithm has a lineage
    return member.lineage_id


def _finite(value: float) -> float:
    """Selection treats NaN (and a failed evaluation's worst value) as the lowest value."""
    return value if value == value else -math.inf


def _size(member: Individual, metric: str) -> float:
    value = float((member.metrics or {})[metric])
    return value if value == value else math.inf


def _front(f0: np.ndarray, f1: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """The mask of the two-objective minimisation front; of members at one point only the
    newest (largest id) is kept."""
    le0 = f0[None, :] <= f0[:, None]
    le1 = f1[None, :] <= f1[:, None]
    strictly = (f0[None, :] < f0[:, None]) | (f1[None, :] < f1[:, None])
    same = (f0[None, :] == f0[:, None]) & (f1[None, :] == f1[:, None])
    dominated = (le0 & le1 & strictly) | (same & (ids[None, :] > ids[:, None]))
    mask: np.ndarray = ~dominated.any(axis=1)
    return mask
