"""Progress bars for the driver: one bar per experiment, in generations recorded."""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import TracebackType

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from evoplat.cli._common import err
from evoplat.jobs import ResolvedRun
from evoplat.records import GenerationRecord, RunRecord


class DriverProgress:
    """Implements :class:`evoplat.driver.Progress` with rich (on stderr)."""

    def __init__(self, *, enabled: bool = True):
        self._enabled = enabled
        self._bars = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("generations"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=err,
            disable=not enabled,
        )
        self._task_of_run: dict[int, TaskID] = {}
        self._tasks: dict[str, TaskID] = {}
        self._objective: dict[str, tuple[str, str]] = {}
        self._best: dict[str, float] = {}
        self._done: dict[str, int] = {}
        self._total_runs: dict[str, int] = {}

    def __enter__(self) -> DriverProgress:
        self._bars.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._bars.stop()

    def claimed(self, runs: Sequence[RunRecord]) -> None:
        for run in runs:
            name = run.experiment
            if name not in self._tasks:
                self._tasks[name] = self._bars.add_task(name, total=0)
                self._objective[name] = _objective(run)
                self._done[name] = 0
                self._total_runs[name] = 0
            task = self._tasks[name]
            self._task_of_run[run.id] = task
            self._total_runs[name] += 1
            done = 0 if run.generation is None else run.generation + 1
            self._bars.update(task, total=(self._bars.tasks[task].total or 0) + run.generations + 1)
            self._bars.advance(task, done)
        self._describe()

    def planned(self, description: str) -> None:
        if self._enabled:
            err.print(description, markup=False)

    def recorded(self, record: GenerationRecord, generations: int) -> None:
        task = self._task_of_run.get(record.run_id)
        if task is None:
            return
        name = _name_of(self._tasks, task)
        metric, goal = self._objective[name]
        value = record.summary.get(f"best_{metric}")
        if value is not None and math.isfinite(value):
            best = self._best.get(name)
            better = best is None or (value < best if goal == "min" else value > best)
            if better:
                self._best[name] = value
                self._describe()
        self._bars.advance(task, 1)

    def finished(self, run_id: int, status: str) -> None:
        task = self._task_of_run.get(run_id)
        if task is None:
            return
        self._done[_name_of(self._tasks, task)] += 1
        self._describe()

    def _describe(self) -> None:
        for name, task in self._tasks.items():
            metric, _ = self._objective[name]
            best = self._best.get(name)
            best_text = f", best {metric} {best:.4g}" if best is not None else ""
            self._bars.update(
                task,
                description=f"{name}: {self._done[name]}/{self._total_runs[name]} runs{best_text}",
            )


def _name_of(tasks: dict[str, TaskID], task: TaskID) -> str:
    return next(name for name, t in tasks.items() if t == task)


def _objective(run: RunRecord) -> tuple[str, str]:
    resolved = ResolvedRun.of(run)
    return resolved.primary, resolved.goal
