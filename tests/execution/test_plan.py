"""The planner: segment tasks for cheap evaluations, generation chunks for costly ones, and the
chunk sizes that keep every worker busy while batching as many worlds as the work allows."""

from __future__ import annotations

import math

import pytest

from evoplat.execution._plan import MAX_RUNS_PER_TASK, SEGMENT_BELOW_SECONDS, make_plan


def plan(**kw: object):  # type: ignore[no-untyped-def]
    settings = {
        "requested": "auto",
        "generation_seconds": 1.0,
        "population": 100,
        "runs": 1,
        "workers": 4,
        "task_seconds": 1.0,
    }
    settings.update(kw)
    return make_plan(**settings)  # type: ignore[arg-type]


def test_cheap_generations_run_as_segments_of_several_runs() -> None:
    p = plan(generation_seconds=SEGMENT_BELOW_SECONDS / 10, runs=40, workers=4)
    assert p.unit == "segment"
    assert p.runs_per_task == 5  # 40 runs over 2 tasks per worker
    assert p.generations_per_task == round(1.0 / (0.025 * 5))
    assert plan(generation_seconds=0.001, runs=10_000, workers=1).runs_per_task == (
        MAX_RUNS_PER_TASK
    )


def test_one_costly_run_is_spread_over_every_worker() -> None:
    # 100 genomes of 0.1 s: a chunk of 10 fills task_seconds; over 16 workers at most 7.
    p = plan(generation_seconds=10.0, runs=1, workers=16)
    assert (p.unit, p.chunk) == ("generation", math.ceil(100 / 16))
    assert plan(generation_seconds=10.0, runs=1, workers=2).chunk == 10


@pytest.mark.parametrize("workers", [16, 400])
def test_many_runs_keep_chunks_at_task_seconds_on_many_workers(workers: int) -> None:
    # 150 runs x 100 genomes in flight: 37 or more genomes per worker, so a chunk is the
    # task_seconds' worth (10 genomes of 0.1 s), not population / workers (1 at 400).
    p = plan(generation_seconds=10.0, runs=150, workers=workers)
    assert p.chunk == 10


def test_a_chunk_never_exceeds_a_population_or_what_the_workers_can_share() -> None:
    assert plan(generation_seconds=1.0, population=8, runs=100, workers=2).chunk == 8
    # 3 runs of 10 on 30 workers: one genome per task, every worker busy.
    assert plan(generation_seconds=10.0, population=10, runs=3, workers=30).chunk == 1
    # Unmeasured cost: one chunk per worker's share.
    p = plan(requested="generation", generation_seconds=math.inf, population=10, runs=2, workers=4)
    assert p.chunk == 5
