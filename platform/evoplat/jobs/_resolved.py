"""A stored run, resolved once: what the driver, the CLI and the analysis read of it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from evoplat.families import Family, load_family
from evoplat.jobs._spec import ExecutionSettings
from evoplat.records import RunRecord, RunSetup


@dataclass(frozen=True)
class ResolvedRun:
    """A run resolved once from its record: its setup, its family with resolved parameters,
    its population, its objectives and its execution settings.

    Everything that reads a run's parameters reads them here, never from ``run.params``.
    """

    run: RunRecord
    setup: RunSetup
    family: Family[Any]
    family_params: dict[str, Any]
    population: int
    objectives: tuple[str, ...]
    """The algorithm's objectives (the family's defaults where the job names none)."""
    execution: ExecutionSettings = field(default_factory=ExecutionSettings)

    @classmethod
    def of(cls, run: RunRecord, execution: ExecutionSettings | None = None) -> ResolvedRun:
        """Resolve ``run``; ``execution`` defaults to the documented defaults."""
        setup = run.setup()
        family = load_family(setup.family)
        params = setup.algorithm_params
        # stochastic-pareto and scaffolding-lineages name "objectives"; age-pareto names its
        # one performance "objective" (its second objective is the age).
        single = params.get("objective")
        named = params.get("objectives") or ((single,) if single else ())
        return cls(
            run=run,
            setup=setup,
            family=family,
            family_params=family.resolve(setup.family_params),
            population=int(setup.algorithm_params.get("population") or 1),
            objectives=tuple(named) or tuple(family.objectives),
            execution=execution or ExecutionSettings(),
        )

    @property
    def primary(self) -> str:
        """The first objective: the one progress and status report."""
        return self.objectives[0]

    @property
    def goal(self) -> str:
        """Whether the primary objective is minimised (``"min"``) or maximised (``"max"``)."""
        return self.family.metric(self.primary).goal or "min"

    @property
    def key(self) -> tuple[Any, ...]:
        """Runs with equal keys share a plan (and their genomes an evaluation batch)."""
        return (
            self.setup.family,
            self.family.evaluation_key(self.family_params),
            self.population,
            self.execution.unit,
            self.execution.task_seconds,
        )
