"""What a driver reports while it works, and what one :meth:`Driver.work` call did."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from evoplat.records import GenerationRecord, RunRecord


class Progress(Protocol):
    """What the driver reports while it works (the CLI draws progress bars from it)."""

    def claimed(self, runs: Sequence[RunRecord]) -> None: ...

    def planned(self, description: str) -> None: ...

    def recorded(self, record: GenerationRecord, generations: int) -> None: ...

    def finished(self, run_id: int, status: str) -> None: ...


class Silent:
    def claimed(self, runs: Sequence[RunRecord]) -> None:
        pass

    def planned(self, description: str) -> None:
        pass

    def recorded(self, record: GenerationRecord, generations: int) -> None:
        pass

    def finished(self, run_id: int, status: str) -> None:
        pass


@dataclass
class WorkSummary:
    """What one :meth:`Driver.work` call did."""

    finished: list[int] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)
    interrupted: list[int] = field(default_factory=list)
    lost: list[int] = field(default_factory=list)
    """Runs whose lease this driver lost while working them."""
    given_up: list[int] = field(default_factory=list)
    """Of those, the ones nobody works on now (set by the caller that checks)."""
    generations: int = 0
    genomes: int = 0
    seconds: float = 0.0
    stopped: bool = False
    record_seconds: float = 0.0
    """Time spent writing generations."""
    task_seconds: float = 0.0
    """Compute time the finished work units reported (summed over workers)."""
    tasks: int = 0
    evaluations: int = 0
    """Genomes simulated."""
    cache_hits: int = 0
    """Genomes whose metrics came from a worker's memo of earlier evaluations."""
