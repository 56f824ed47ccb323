"""The executor contract: run work units (see ``_work``) somewhere and hand back results.

Submitting returns a :class:`Ticket` at once; :meth:`Executor.wait` returns the tickets that are
done; :meth:`Executor.result` returns a done ticket's value or raises :class:`TaskFailed`.
Executors never decide anything about runs: the driver does.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from evoplat.execution._units import WorkUnit

_ids = itertools.count()


@dataclass(eq=False)
class Ticket:
    """A submitted work unit (see :mod:`._units`) and its attempt."""

    unit: WorkUnit
    attempt: int = 1
    faults: int = 0
    """Earlier attempts that failed because the work raised (not because a worker died)."""
    id: int = field(default_factory=lambda: next(_ids))
    stop: Callable[[], bool] | None = None
    """The submitter's stop flag. Work run in the submitter's process (the inline executor)
    checks it between steps and is abandoned once it is set: the ticket is then never done,
    as a cancelled remote task would not be. Remote executors ignore it (the submitter cancels
    their tasks instead)."""


class TaskFailed(Exception):
    """A work unit raised or its worker died.

    Attributes:
        worker: ``host:pid`` of the worker, when known.
        error: one line saying what happened.
        system: the worker or node died (as opposed to the work raising).
    """

    def __init__(self, error: str, worker: str = "unknown", *, system: bool = False):
        super().__init__(error)
        self.error = error
        self.worker = worker
        self.system = system


class Executor(ABC):
    """Runs work units; see the module docstring."""

    @property
    @abstractmethod
    def workers(self) -> int:
        """How many work units can run at once."""

    @property
    def description(self) -> str:
        return f"{type(self).__name__} with {self.workers} worker{'' if self.workers == 1 else 's'}"

    @abstractmethod
    def submit(self, ticket: Ticket) -> Ticket:
        """Start a work unit."""

    @abstractmethod
    def wait(self, tickets: Sequence[Ticket], timeout: float | None) -> list[Ticket]:
        """The tickets among ``tickets`` that are done (at least one unless timed out)."""

    @abstractmethod
    def result(self, ticket: Ticket) -> Any:
        """A done ticket's value; raises :class:`TaskFailed`."""

    def cancel(self, tickets: Sequence[Ticket]) -> None:  # noqa: B027 - optional
        """Stop work units that are no longer wanted (best effort)."""

    def close(self) -> None:  # noqa: B027 - optional
        """Release the workers."""
