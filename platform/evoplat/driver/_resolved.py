"""A claimed run, resolved once for the driver."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from evoplat.families import Family, load_family
from evoplat.jobs import ExecutionSettings
from evoplat.records import RunRecord, RunSetup


@dataclass(frozen=True)
class ResolvedRun:
    """A claimed run, resolved once: its setup, its family with resolved parameters, its
    execution settings, and the key of the runs that are planned and evaluated together."""

    run: RunRecord
    setup: RunSetup
    family: Family[Any]
    family_params: dict[str, Any]
    population: int
    execution: ExecutionSettings

    @classmethod
    def of(cls, run: RunRecord, execution: ExecutionSettings) -> ResolvedRun:
        setup = run.setup()
        family = load_family(setup.family)
        return cls(
            run=run,
            setup=setup,
            family=family,
            family_params=family.resolve(setup.family_params),
            population=int(setup.algorithm_params.get("population") or 1),
            execution=execution,
        )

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
