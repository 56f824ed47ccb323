"""Planning a group of runs that evaluate alike: measure what a generation costs, pick a unit."""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from typing import Any

from evoplat.execution import Executor, Plan, Probe, TaskFailed, Ticket

log = logging.getLogger(__name__)


@dataclass
class PlanState:
    """A group's plan, and how many generations a segment task now advances (re-estimated
    from each segment's measured time)."""

    plan: Plan
    generations_per_task: int
    family: str
    params: dict[str, Any]
    task_seconds: float


def generation_seconds(executor: Executor, probe: Probe, stop: threading.Event) -> float | None:
    """What evaluating one generation of ``probe``'s family costs, measured on a worker:
    ``math.inf`` if the measurement failed (the per-generation unit is then safe), ``None`` if
    ``stop`` was set while waiting."""
    ticket = Ticket(probe, stop=stop.is_set)
    executor.submit(ticket)
    while not executor.wait([ticket], timeout=1.0):
        if stop.is_set():
            executor.cancel([ticket])
            return None
    try:
        return float(executor.result(ticket))
    except TaskFailed as exc:
        log.warning("measuring evaluation cost failed (%s); using per-generation tasks", exc.error)
        return math.inf
