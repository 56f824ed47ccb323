"""The inline executor: work units run in the calling process (tests, debugging, `evaluate`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from evoplat.execution import _work
from evoplat.execution._contract import Executor, TaskFailed, Ticket
from evoplat.execution._units import run_unit


class InlineExecutor(Executor):
    """Runs each work unit when it is submitted; behaves like the Ray executor otherwise."""

    def __init__(self) -> None:
        self._done: dict[int, tuple[bool, Any]] = {}

    @property
    def workers(self) -> int:
        return 1

    def submit(self, ticket: Ticket) -> Ticket:
        stop = ticket.stop
        if stop is not None and stop():
            return ticket  # never done: the submitter is stopping and cancels it
        try:
            self._done[ticket.id] = (True, run_unit(ticket.unit, stop))
        except _work.Stopped:
            pass  # abandoned half-way; like a cancelled task, it is never done
        except Exception as exc:  # a work unit's failure is reported, not raised here
            self._done[ticket.id] = (False, TaskFailed(_one_line(exc), _work.worker_name()))
        return ticket

    def wait(self, tickets: Sequence[Ticket], timeout: float | None) -> list[Ticket]:
        return [t for t in tickets if t.id in self._done]

    def result(self, ticket: Ticket) -> Any:
        ok, value = self._done.pop(ticket.id)
        if not ok:
            raise value
        return value

    def cancel(self, tickets: Sequence[Ticket]) -> None:
        for t in tickets:
            self._done.pop(t.id, None)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
