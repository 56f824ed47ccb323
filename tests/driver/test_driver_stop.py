"""Driver.stop() (SIGINT/SIGTERM in the CLI) is honoured by work that runs in the driver's own
process (the inline executor): while measuring evaluation cost, inside a long segment, and
between a generation's chunks. The work in hand is abandoned - no generation half-written - and
the held runs are released as interrupted.

The family is the slow test stub (each genome takes 10 ms). Its N-th evaluation call calls
``stop()`` itself as it begins, as a signal handler would that ran then, and notes which work
function it is in; the test counts the calls made after it. So the stop comes inside the call
the test names however fast or busy the machine is (a watcher thread polling for the N-th call
may wake up calls later)."""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.families import Params
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from stubs import SlowFamily

JOB = """
[experiment]
name = "slow"
seed = 5
replicates = 2
generations = 1000

[family]
name = "slow"
seconds_per_genome = 0.01
fail_on = -1000000

[algorithm]
name = "stochastic-pareto"
population = {population}

[execution]
unit = "{unit}"
cache = false
task_seconds = {task_seconds}
"""


WORK_UNITS = ("probe_cost", "advance_runs", "evaluate_genomes")
"""The work functions of evoplat.execution that evaluate genomes."""


def work_unit() -> str | None:
    """The work function the calling evaluation runs in (the innermost one on the stack)."""
    return next((f.function for f in inspect.stack() if f.function in WORK_UNITS), None)


# A forced segment unit starts with one-generation segments (its cost is not measured), then
# sizes them to task_seconds: with an hour, a run's second segment is 1000 generations long. The
# inline executor runs each run's first segment as it is submitted (calls 1 and 2); the first
# result is recorded after run 1's second segment is sent, and the stop comes inside that one
# (call 3), so run 1's generation 0 is the only one recorded. Measuring the cost of a generation
# of 5000 genomes times batches of 1, 2, 4, ... 128 genomes after a warm-up (calls 1 to 9); the
# chunks of a generation follow (call 12 is its third).
@pytest.mark.parametrize(
    "unit, population, stop_at, task_seconds, recorded, inside",
    [
        ("auto", 5000, 2, 1.0, 0, "probe_cost"),
        ("segment", 10, 3, 3600.0, 1, "advance_runs"),
        ("generation", 5000, 12, 1.0, 0, "evaluate_genomes"),
    ],
    ids=["while-measuring-cost", "inside-a-segment", "between-chunks"],
)
def test_stop_is_honoured_by_inline_work(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    unit: str,
    population: int,
    stop_at: int,
    task_seconds: float,
    recorded: int,
    inside: str,
) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'runs.db'}")
    job = write_job(
        tmp_path, JOB.format(unit=unit, population=population, task_seconds=task_seconds)
    )
    experiment, _ = submit(store, load_job(job))
    driver = Driver(store, InlineExecutor())
    calls: list[str | None] = []  # per evaluation call, the work function it ran in
    evaluate_batch = SlowFamily.evaluate_batch

    def evaluate_and_stop(
        family: SlowFamily, genomes: Sequence[tuple[int, int]], params: Params
    ) -> dict[str, np.ndarray]:
        calls.append(work_unit())
        if len(calls) == stop_at:
            driver.stop()
        metrics: dict[str, np.ndarray] = evaluate_batch(family, genomes, params)
        return metrics

    monkeypatch.setattr(SlowFamily, "evaluate_batch", evaluate_and_stop)
    summary = driver.work(experiment_id=experiment.id)
    assert len(calls) >= stop_at, "the driver finished before it was stopped"
    assert calls[stop_at - 1] == inside, calls  # the stop came where the test says
    # The evaluation call in progress when stop() came was the last one begun.
    assert len(calls) == stop_at, calls
    assert summary.stopped
    runs = store.runs(experiment.id)
    assert sorted(summary.interrupted) == sorted(r.id for r in runs)
    assert {r.status for r in runs} == {"interrupted"}
    assert all(r.lease_owner is None for r in runs)
    assert summary.generations == recorded  # the work in hand was abandoned, never half-recorded
    store.close()
