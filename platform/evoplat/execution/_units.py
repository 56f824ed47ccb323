"""The work units, typed: what a :class:`~evoplat.execution.Ticket` asks an executor to run.

Each unit is a frozen record of its inputs, sent as it is to a worker, and :func:`run_unit`
runs it there. A unit also carries where its result belongs (the runs, the chunk's place): the
work ignores that, the driver reads it when the result comes back.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from evoplat.execution import _work
from evoplat.execution._program import RunState


@dataclass(frozen=True)
class Probe:
    """Measure the seconds one evaluation batch of ``population`` typical genomes takes."""

    family: str
    params: dict[str, Any]
    population: int


@dataclass(frozen=True)
class Segment:
    """Advance runs in lockstep by up to ``generations`` generations (cheap families): gives
    one :class:`~evoplat.execution.SegmentResult` per run."""

    states: tuple[RunState, ...]
    generations: int
    cache: bool
    attempts: int

    @property
    def run_ids(self) -> tuple[int, ...]:
        return tuple(s.setup.run_id for s in self.states)


@dataclass(frozen=True)
class Chunk:
    """Evaluate part of one generation of one run (costly families): gives an
    :class:`~evoplat.execution.EvaluationResult`. ``run_id``, ``generation``, ``index`` and
    ``start`` (its first genome's position) say where the result belongs."""

    family: str
    params: dict[str, Any]
    data: tuple[bytes, ...]
    cache: bool
    attempts: int
    run_id: int
    generation: int
    index: int
    start: int


WorkUnit = Probe | Segment | Chunk


def run_unit(unit: WorkUnit, stop: Callable[[], bool] | None = None) -> Any:
    """Run ``unit`` here; ``stop`` (in the submitter's process) abandons it between steps."""
    if isinstance(unit, Segment):
        return _work.advance_runs(
            list(unit.states), unit.generations, unit.cache, unit.attempts, stop=stop
        )
    if isinstance(unit, Chunk):
        return _work.evaluate_genomes(
            unit.family, unit.params, list(unit.data), unit.cache, unit.attempts, stop=stop
        )
    return _work.probe_cost(unit.family, unit.params, unit.population, stop=stop)
