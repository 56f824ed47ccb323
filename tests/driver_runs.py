"""Running a job through the driver with the inline executor, and watching what it records.

Shared by the driver tests (test modules do not import one another).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from evoplat.driver import Driver, WorkSummary, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.records import ExperimentRecord, GenerationRecord, RunRecord
from evoplat.store import open_store


class Hook:
    """A progress sink that can act after the n-th recorded generation."""

    def __init__(
        self, after: int = -1, action: Callable[[GenerationRecord], object] | None = None
    ) -> None:
        self.after, self.action, self.count = after, action, 0
        self.records: list[GenerationRecord] = []
        self.plan = ""

    def claimed(self, runs: list[RunRecord]) -> None:
        """Nothing to do when runs are claimed."""

    def planned(self, description: str) -> None:
        """Remember the driver's plan (its unit of distribution)."""
        self.plan = description

    def recorded(self, record: GenerationRecord, generations: int) -> None:
        """Count the record, and act once the ``after``-th has been recorded."""
        self.count += 1
        self.records.append(record)
        if self.count == self.after and self.action is not None:
            self.action(record)

    def finished(self, run_id: int, status: str) -> None:
        """Nothing to do when a run ends."""


def run_job(
    url: str, job: Path, overrides: list[str] | None = None, **driver_kw: Any
) -> tuple[ExperimentRecord, WorkSummary]:
    """Submit ``job`` (with ``overrides``) to the store at ``url`` and work it to the end with
    an inline-executor driver; returns the experiment and the driver's summary."""
    store = open_store(url)
    try:
        exp, _ = submit(store, load_job(job, overrides or []))
        driver = Driver(store, InlineExecutor(), **driver_kw)
        summary = driver.work(experiment_id=exp.id)
        return exp, summary
    finally:
        store.close()
