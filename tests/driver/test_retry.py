"""The retry policy, case by case (the worker-death and failing-family tests run it for real)."""

from __future__ import annotations

from evoplat.driver._retry import SYSTEM_ATTEMPTS, next_step
from evoplat.execution import Chunk, Segment, TaskFailed, Ticket

CHUNK = Chunk("arrowbot", {}, (b"",), True, 3, run_id=1, generation=0, index=0, start=0)
SEGMENT = Segment((), 5, True, 3)


def test_work_that_raises_is_retried_until_max_attempts_then_fails() -> None:
    raised = TaskFailed("ValueError: x")
    assert next_step(Ticket(CHUNK, attempt=1, faults=0), raised, 3, runs=1) == ("retry", 1)
    assert next_step(Ticket(CHUNK, attempt=2, faults=1), raised, 3, runs=1) == ("retry", 2)
    assert next_step(Ticket(CHUNK, attempt=3, faults=2), raised, 3, runs=1) == ("fail", 3)


def test_a_dead_worker_does_not_count_against_the_work() -> None:
    died = TaskFailed("worker died", system=True)
    assert next_step(Ticket(CHUNK, attempt=1, faults=2), died, 3, runs=1) == ("retry", 2)
    last = Ticket(CHUNK, attempt=SYSTEM_ATTEMPTS, faults=0)
    assert next_step(last, died, 3, runs=1) == ("fail", 0)


def test_a_failing_segment_of_several_runs_is_split_to_find_the_run_at_fault() -> None:
    raised = TaskFailed("ValueError: x")
    assert next_step(Ticket(SEGMENT, attempt=3, faults=2), raised, 3, runs=4) == ("split", 3)
    assert next_step(Ticket(SEGMENT, attempt=3, faults=2), raised, 3, runs=1) == ("fail", 3)
