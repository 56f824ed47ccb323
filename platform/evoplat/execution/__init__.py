"""Executors and the work units they run.

``InlineExecutor`` runs work in the calling process (tests, debugging); ``RayExecutor`` runs it
on Ray (this package is the only one that imports ray, and only when a Ray executor is made).
"""

from __future__ import annotations

from evoplat.execution._contract import Executor, TaskFailed, Ticket
from evoplat.execution._guard import GenomeFailure, worst_metrics
from evoplat.execution._inline import InlineExecutor
from evoplat.execution._plan import Plan, generations_for, make_plan
from evoplat.execution._program import RunProgram, RunState
from evoplat.execution._units import Chunk, Probe, Segment, WorkUnit, run_unit
from evoplat.execution._work import (
    EvaluationResult,
    SegmentResult,
    advance_runs,
    evaluate_genomes,
    probe_cost,
    worker_name,
)

__all__ = [
    "Chunk",
    "EvaluationResult",
    "Executor",
    "GenomeFailure",
    "InlineExecutor",
    "Plan",
    "Probe",
    "RunProgram",
    "RunState",
    "Segment",
    "SegmentResult",
    "TaskFailed",
    "Ticket",
    "WorkUnit",
    "advance_runs",
    "evaluate_genomes",
    "generations_for",
    "make_plan",
    "probe_cost",
    "ray_executor",
    "run_unit",
    "worker_name",
    "worst_metrics",
]


def ray_executor(address: str | None = None, num_cpus: int | None = None) -> Executor:
    """A :class:`~evoplat.execution._ray.RayExecutor` (imports ray on first use)."""
    from evoplat.execution._ray import RayExecutor

    return RayExecutor(address, num_cpus)
