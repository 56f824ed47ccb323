"""The retry policy: what the driver does with a work unit that failed."""

from __future__ import annotations

from typing import Literal

from evoplat.execution import Segment, TaskFailed, Ticket

SYSTEM_ATTEMPTS = 10
"""Attempts of a work unit whose workers keep dying before its run fails."""


def next_step(
    ticket: Ticket, exc: TaskFailed, max_attempts: int, *, runs: int
) -> tuple[Literal["retry", "split", "fail"], int]:
    """What to do after ``ticket`` failed with ``exc`` (its unit worked ``runs`` runs), and
    the faults counted so far (attempts that failed because the work raised).

    A dead worker or node says nothing about the work: it is retried on another worker up to
    :data:`SYSTEM_ATTEMPTS` times. Work that raises is retried up to ``max_attempts`` times;
    then a segment of several runs is split, each run retried alone with one attempt left, to
    find the run at fault; otherwise the unit's runs fail.
    """
    faults = ticket.faults + (0 if exc.system else 1)
    if (exc.system and ticket.attempt < SYSTEM_ATTEMPTS) or (
        not exc.system and faults < max_attempts
    ):
        return "retry", faults
    if isinstance(ticket.unit, Segment) and runs > 1:
        return "split", faults
    return "fail", faults
