"""A run's program: its family and algorithm, turning ask/tell into generation records.

The same program runs in the driver (evaluations farmed out in chunks) or inside a worker
(several generations at once, for cheap families). Either way it is rebuilt from a
:class:`RunState` - the run's setup plus its last checkpoint and the genomes that checkpoint
names - so where it runs never changes what it computes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from evoplat.algorithms import Algorithm, Individual, load_algorithm
from evoplat.execution._guard import GenomeFailure
from evoplat.families import Family, Metrics, load_family
from evoplat.records import (
    Checkpoint,
    FailureRecord,
    GenerationRecord,
    GenomeRecord,
    RunSetup,
    genome_record,
)


@dataclass(frozen=True)
class RunState:
    """Everything needed to continue a run: its setup and its last checkpoint (if any)."""

    setup: RunSetup
    checkpoint: Checkpoint | None

    @property
    def next_generation(self) -> int:
        return 0 if self.checkpoint is None else self.checkpoint.generation + 1

    @property
    def finished(self) -> bool:
        return self.next_generation > self.setup.generations


class RunProgram:
    """One run's family and algorithm, one generation at a time."""

    def __init__(
        self,
        setup: RunSetup,
        family: Family[Any],
        family_params: dict[str, Any],
        algorithm: Algorithm,
    ):
        self.setup = setup
        self.family = family
        self.family_params = family_params
        self._algorithm = algorithm
        self._asked: list[Individual] = []
        self._asked_data: list[bytes] | None = None
        self._members: dict[int, GenomeRecord] = {}
        self._last_generation: int | None = None

    @classmethod
    def build(cls, state: RunState) -> RunProgram:
        """The program at ``state`` (a fresh run when it has no checkpoint)."""
        setup = state.setup
        family = load_family(setup.family)
        fparams = family.resolve(setup.family_params)
        algorithm_cls = load_algorithm(setup.algorithm)
        aparams = algorithm_cls.resolve(setup.algorithm_params, family)
        cp = state.checkpoint
        if cp is None:
            algorithm = algorithm_cls.create(
                family, fparams, aparams, seed=setup.seed, rng=setup.rng
            )
            program = cls(setup, family, fparams, algorithm)
        else:
            members = [Individual.stored(m, family.decode(m.data, fparams)) for m in cp.members]
            algorithm = algorithm_cls.restore(family, fparams, aparams, cp.state, members)
            program = cls(setup, family, fparams, algorithm)
            program._members = {m.genome_id: m for m in cp.members}
            program._last_generation = cp.generation
        return program

    @property
    def run_id(self) -> int:
        return self.setup.run_id

    @property
    def generation(self) -> int:
        """The generation the next :meth:`ask` belongs to."""
        return self._algorithm.generation

    @property
    def finished(self) -> bool:
        return self._algorithm.generation > self.setup.generations

    @property
    def evaluation_key(self) -> tuple[Any, ...]:
        """Programs with equal keys may share one evaluation batch."""
        return (self.setup.family, self.family.evaluation_key(self.family_params))

    def ask(self) -> list[Any]:
        """The genomes to evaluate this generation (family values), in genome-id order."""
        self._asked = self._algorithm.ask()
        self._asked_data = None
        return [ind.genome for ind in self._asked]

    def asked_data(self) -> list[bytes]:
        """The asked genomes as the family's bytes (for sending to workers and storing)."""
        if self._asked_data is None:
            encode, p = self.family.encode, self.family_params
            self._asked_data = [encode(ind.genome, p) for ind in self._asked]
        return self._asked_data

    def tell(
        self, metrics: Sequence[Metrics], failures: Sequence[GenomeFailure] = ()
    ) -> GenerationRecord:
        """Finish the generation with the metrics of the asked genomes (same order) and the
        failed evaluation attempts among them (positions in the asked order)."""
        data = self.asked_data()
        failed = tuple(
            FailureRecord(
                self.setup.run_id,
                self._algorithm.generation,
                None if f.position is None else self._asked[f.position].genome_id,
                f.attempt,
                f.worker,
                f.error,
            )
            for f in failures
        )
        outcome = self._algorithm.tell(metrics)
        rows = tuple(ind.row(blob) for ind, blob in zip(outcome.new, data, strict=True))
        state = self._algorithm.state()
        keep = self._algorithm.required_members(state)
        new = {row[0]: row for row in rows}
        members: dict[int, GenomeRecord] = {}
        for gid in keep:
            old = self._members.get(gid)
            members[gid] = old if old is not None else genome_record(new[gid])
        self._members = members
        self._last_generation = outcome.generation
        self._asked = []
        self._asked_data = None
        return GenerationRecord(
            run_id=self.setup.run_id,
            generation=outcome.generation,
            genome_rows=rows,
            population=outcome.population,
            front=outcome.front,
            best_genome_id=outcome.best_id,
            summary=outcome.summary,
            checkpoint=state,
            failures=failed,
            lineages=outcome.lineages,
        )

    def run_state(self) -> RunState:
        """The program's state at the current generation boundary."""
        if self._last_generation is None:
            return RunState(self.setup, None)
        state = self._algorithm.state()
        members = tuple(self._members[g] for g in self._algorithm.required_members(state))
        cp = Checkpoint(self.setup.run_id, self._last_generation, state, members)
        return RunState(self.setup, cp)
