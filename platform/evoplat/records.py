"""Plain frozen records that cross boundaries: store <-> driver <-> workers.

They hold only JSON-able values and bytes, never ORM rows, so they can be sent to Ray workers
and returned from the store without surprises.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "RUN_STATUSES",
    "Checkpoint",
    "ExperimentRecord",
    "FailureRecord",
    "GenerationRecord",
    "GenomeRecord",
    "LineageRecord",
    "NewExperiment",
    "NewRun",
    "RunRecord",
    "RunSetup",
    "dumps",
    "dumps_numbers",
    "genome_record",
    "genome_row",
]

RUN_STATUSES = ("queued", "running", "interrupted", "finished", "failed")
"""Every status a run can have."""


def dumps(value: Any) -> str:
    """JSON text as evoplat stores it (floats round-trip exactly; infinities as words)."""
    return json.dumps(value, separators=(",", ":"), allow_nan=True)


_KEYS: dict[str, str] = {}


def dumps_numbers(values: dict[str, Any]) -> str:
    """:func:`dumps` of a flat ``{name: number}`` dict, several times faster (same text)."""
    parts = []
    for key, value in values.items():
        name = _KEYS.get(key)
        if name is None:
            name = _KEYS[key] = json.dumps(key)
        kind = type(value)
        if kind is float:
            if value != value or value in (math.inf, -math.inf):
                return dumps(values)
            parts.append(f"{name}:{value!r}")
        elif kind is int:
            parts.append(f"{name}:{value}")
        else:
            return dumps(values)
    return "{" + ",".join(parts) + "}"


@dataclass(frozen=True, slots=True)
class GenomeRecord:
    """A genome as stored: once per run, with its provenance and all its metrics.

    Attributes:
        genome_id: the run's creation index (key together with the run id).
        local_id: the algorithm's tie-break id (equals ``genome_id`` in the default RNG mode).
        parent_id: the parent's ``genome_id``, or ``None``.
        lineage_id: the lineage (for Pareto algorithms: the initial ancestor's genome id).
        birth_generation: the generation that made it.
        operator: how it was made.
        data: the family's compact bytes.
        metrics: every metric, full precision.
    """

    genome_id: int
    local_id: int
    parent_id: int | None
    lineage_id: int | None
    birth_generation: int
    operator: str
    data: bytes
    metrics: dict[str, float]


GenomeRow = tuple[int, int, int | None, int | None, int, str, bytes, str]
"""A genome as transported and written: ``(genome_id, local_id, parent_id, lineage_id,
birth_generation, operator, data, metrics_json)``. Plain tuples with the metrics already
serialised cost a tenth of records to pickle (workers send millions of them)."""


def genome_row(genome: GenomeRecord) -> GenomeRow:
    """The transport form of a genome record."""
    return (
        genome.genome_id,
        genome.local_id,
        genome.parent_id,
        genome.lineage_id,
        genome.birth_generation,
        genome.operator,
        genome.data,
        dumps_numbers(genome.metrics),
    )


def genome_record(row: GenomeRow) -> GenomeRecord:
    """The record form of a transported genome row."""
    gid, local, parent, lineage, birth, operator, data, metrics = row
    return GenomeRecord(gid, local, parent, lineage, birth, operator, data, json.loads(metrics))


@dataclass(frozen=True)
class LineageRecord:
    """A lineage of a run as an algorithm keeps it (scaffolding meta-evolution): genomes that
    share one set of algorithm-level values (``data``, e.g. the scaffolding coefficients) and
    one age.

    Attributes:
        lineage_id: the run's lineage number (the ``lineage_id`` of its genomes).
        born_generation: the generation that made it.
        origin: how it was made (``initial``, ``random``, ``coefficients-mutated``, ...).
        parent_lineage_id: the lineage it was made from, if any.
        data: its JSON values (``{"coefficients": [...]}``).
        ended_generation: the generation that discarded it (``None`` while it lives).
    """

    lineage_id: int
    born_generation: int
    origin: str
    parent_lineage_id: int | None
    data: dict[str, Any]
    ended_generation: int | None = None


@dataclass(frozen=True)
class GenerationRecord:
    """Everything one generation of one run writes, in one transaction.

    Attributes:
        run_id: the run.
        generation: the generation's index (0 = the initial population).
        genome_rows: the genomes made this generation, in genome-id order (transport form,
            see :data:`GenomeRow`; :attr:`genomes` gives them as records).
        population: the population's genome ids in population order.
        front: the Pareto front's genome ids in population order.
        best_genome_id: the generation's best genome.
        summary: per-generation numbers (``best_error``, ``mu_l1``, ...).
        checkpoint: the algorithm's state after this generation.
        failures: the failed evaluation attempts of this generation's genomes (recorded in
            the same transaction).
        lineages: the lineages born or discarded this generation (recorded in the same
            transaction; a lineage is written when born and again when it ends).
    """

    run_id: int
    generation: int
    genome_rows: tuple[GenomeRow, ...]
    population: tuple[int, ...]
    front: tuple[int, ...]
    best_genome_id: int
    summary: dict[str, float]
    checkpoint: dict[str, Any]
    failures: tuple[FailureRecord, ...] = ()
    lineages: tuple[LineageRecord, ...] = ()

    @classmethod
    def of(
        cls,
        run_id: int,
        generation: int,
        genomes: tuple[GenomeRecord, ...] | list[GenomeRecord],
        population: tuple[int, ...] | list[int],
        front: tuple[int, ...] | list[int],
        best_genome_id: int,
        summary: dict[str, float],
        checkpoint: dict[str, Any],
    ) -> GenerationRecord:
        """Build a record from genome records."""
        return cls(
            run_id,
            generation,
            tuple(genome_row(g) for g in genomes),
            tuple(population),
            tuple(front),
            best_genome_id,
            summary,
            checkpoint,
        )

    @property
    def genomes(self) -> tuple[GenomeRecord, ...]:
        """The new genomes as records."""
        return tuple(genome_record(r) for r in self.genome_rows)

    @property
    def children(self) -> int:
        """Genomes made by variation (the initial population counts as none)."""
        return len(self.genome_rows) if self.generation > 0 else 0


@dataclass(frozen=True)
class RunSetup:
    """What is needed to build a run's program anywhere (driver or worker).

    Attributes:
        run_id: the run.
        family: the family's name (an installed ``evoplat.families`` entry point).
        family_params: resolved family parameters.
        algorithm: the algorithm's name.
        algorithm_params: resolved algorithm parameters.
        seed: the run seed.
        rng: the RNG mode.
        generations: the last generation to make (the initial population is generation 0).
    """

    run_id: int
    family: str
    family_params: dict[str, Any]
    algorithm: str
    algorithm_params: dict[str, Any]
    seed: int
    rng: str
    generations: int


@dataclass(frozen=True)
class Checkpoint:
    """A run's state after its last recorded generation, with the genomes it refers to."""

    run_id: int
    generation: int
    state: dict[str, Any]
    members: tuple[GenomeRecord, ...] = ()


@dataclass(frozen=True)
class NewRun:
    """A run to create: its place in the sweep, its seed and its full parameters."""

    point_index: int
    replicate: int
    seed: int
    params: dict[str, Any]
    point: dict[str, Any]

    @property
    def generations(self) -> int:
        """How many generations the run evolves (its resolved ``experiment.generations``)."""
        return int(self.params["experiment"]["generations"])


@dataclass(frozen=True)
class NewExperiment:
    """An experiment to create with all its runs (status ``queued``)."""

    name: str
    spec: dict[str, Any]
    job_file: str | None
    code_version: str
    seed: int
    runs: tuple[NewRun, ...]


@dataclass(frozen=True)
class ExperimentRecord:
    """A stored experiment."""

    id: int
    name: str
    spec: dict[str, Any]
    job_file: str | None
    code_version: str
    seed: int
    created_at: float
    run_counts: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class RunRecord:
    """A stored run with its progress.

    ``generation`` is the last recorded generation (``None`` before generation 0 is written);
    ``summary`` is that generation's summary.
    """

    id: int
    experiment_id: int
    experiment: str
    point_index: int
    replicate: int
    seed: int
    params: dict[str, Any]
    point: dict[str, Any]
    status: str
    generation: int | None
    generations: int
    lease_owner: str | None
    lease_expires_at: float | None
    heartbeat_at: float | None
    started_at: float | None
    finished_at: float | None
    error: str | None
    summary: dict[str, float] | None = None
    claimed_from: dict[str, Any] | None = field(default=None, compare=False, repr=False)
    """Set by a claim: the run's status, lease, heartbeat, start time and error just before
    it, so that :meth:`~evoplat.store.Store.undo_claim` can put them back."""

    def setup(self) -> RunSetup:
        """The program setup for this run."""
        p = self.params
        return RunSetup(
            run_id=self.id,
            family=p["family"]["name"],
            family_params={k: v for k, v in p["family"].items() if k != "name"},
            algorithm=p["algorithm"]["name"],
            algorithm_params={k: v for k, v in p["algorithm"].items() if k != "name"},
            seed=self.seed,
            rng=p["experiment"]["rng"],
            generations=self.generations,
        )


@dataclass(frozen=True)
class FailureRecord:
    """One failed evaluation attempt."""

    run_id: int
    generation: int | None
    genome_id: int | None
    attempt: int
    worker: str
    error: str
