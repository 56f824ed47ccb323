"""The algorithm contract: ask/tell with explicit, JSON-serialisable state.

An algorithm owns its run's only random generator and never sees Ray or the store. One
generation is ``ask()`` (the genomes to evaluate, in genome-id order) followed by
``tell(metrics)`` (their metrics, in the same order), which returns the generation's
:class:`Outcome`. Generation 0 is the initial population. :meth:`Algorithm.state` taken after a
``tell`` plus the genomes it names (:meth:`Algorithm.required_members`) restore the algorithm
exactly, so a resumed run equals the uninterrupted one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from evoplat.families import Family, Metrics, ParamSpec, resolve_params
from evoplat.records import GenomeRecord, GenomeRow, LineageRecord, dumps_numbers

MAX_POPULATION = 10_000
"""The largest ``population`` an algorithm accepts (docs/job-files.md#limits): 50 times the
dissertation's largest (200). Pareto selection compares every pair of a generation's genomes,
so its memory grows with the square of the population (about 1.3 GB at the limit)."""


@dataclass(frozen=True, slots=True)
class Individual:
    """A genome as the algorithm knows it.

    Attributes:
        genome_id: the run's creation index (0, 1, 2, ...): the genome's key in the store.
        local_id: the id the algorithm uses to break ties (a newer genome has a larger one).
        parent_id: the parent's ``genome_id`` (``None`` for an initial genome).
        lineage_id: the lineage the genome belongs to.
        birth_generation: the generation whose ``ask`` made it.
        operator: how it was made (``init-dense``, ``controller-insert``, ...).
        genome: the family's genome value.
        metrics: its metrics once evaluated (``None`` before).
    """

    genome_id: int
    local_id: int
    parent_id: int | None
    lineage_id: int | None
    birth_generation: int
    operator: str
    genome: Any
    metrics: Metrics | None = None

    @classmethod
    def stored(cls, record: GenomeRecord, genome: Any) -> Individual:
        """A stored genome, ``genome`` its decoded value (a checkpoint member)."""
        return cls(
            genome_id=record.genome_id,
            local_id=record.local_id,
            parent_id=record.parent_id,
            lineage_id=record.lineage_id,
            birth_generation=record.birth_generation,
            operator=record.operator,
            genome=genome,
            metrics=dict(record.metrics),
        )

    def row(self, data: bytes) -> GenomeRow:
        """The genome as transported and stored, with ``data`` its family's bytes."""
        return (
            self.genome_id,
            self.local_id,
            self.parent_id,
            self.lineage_id,
            self.birth_generation,
            self.operator,
            data,
            dumps_numbers(self.metrics or {}),
        )


@dataclass(frozen=True)
class Outcome:
    """What a generation produced.

    Attributes:
        generation: its index (0 = initial population).
        new: the genomes made this generation, evaluated, in genome-id order.
        population: every member's genome id, in population order.
        front: the Pareto front (or elite), genome ids in population order.
        best_id: the generation's best genome.
        summary: numbers about the generation (``best_<metric>``, family extras).
        lineages: the lineages born or discarded this generation, for algorithms that keep
            lineages (recorded in the store's ``lineages`` table).
    """

    generation: int
    new: tuple[Individual, ...]
    population: tuple[int, ...]
    front: tuple[int, ...]
    best_id: int
    summary: dict[str, float] = field(default_factory=dict)
    lineages: tuple[LineageRecord, ...] = ()


class Algorithm(ABC):
    """A selection scheme over one family, driven by ask/tell."""

    name: ClassVar[str]
    params: ClassVar[tuple[ParamSpec, ...]]
    legacy_rng: ClassVar[bool] = False
    """Whether the algorithm can replay the original evolution server (rng = "evs-legacy")."""

    @classmethod
    def resolve(cls, raw: Mapping[str, Any], family: Family[Any]) -> dict[str, Any]:
        """Validate an ``[algorithm]`` table (without ``name``) for ``family``."""
        return resolve_params(cls.params, raw)

    @classmethod
    @abstractmethod
    def create(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        *,
        seed: int,
        rng: str,
    ) -> Algorithm:
        """A fresh algorithm whose first ``ask`` makes the initial population."""

    @classmethod
    @abstractmethod
    def restore(
        cls,
        family: Family[Any],
        family_params: Mapping[str, Any],
        params: Mapping[str, Any],
        state: Mapping[str, Any],
        members: Sequence[Individual],
    ) -> Algorithm:
        """The algorithm whose :meth:`state` was ``state``; ``members`` are the evaluated
        genomes named by :meth:`required_members`."""

    @staticmethod
    @abstractmethod
    def required_members(state: Mapping[str, Any]) -> list[int]:
        """The genome ids :meth:`restore` needs (loaded from the store)."""

    @property
    @abstractmethod
    def generation(self) -> int:
        """The generation the next ``ask`` belongs to."""

    @abstractmethod
    def ask(self) -> list[Individual]:
        """The genomes to evaluate this generation, in genome-id order."""

    @abstractmethod
    def tell(self, metrics: Sequence[Metrics]) -> Outcome:
        """Apply the metrics of the last ``ask`` (same order) and finish the generation."""

    @abstractmethod
    def state(self) -> dict[str, Any]:
        """JSON state at the current generation boundary."""
