"""The driver with the inline executor: what it records, leases, failures, stop and resume."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from evoplat.driver import Driver, Owner, holder_is_dead, submit
from evoplat.execution import Chunk, InlineExecutor, Segment, Ticket
from evoplat.jobs import load_job
from evoplat.records import GenerationRecord
from evoplat.store import SqlStore, open_store

import stubs
from conftest import write_job
from dbdump import assert_same_results, dump
from driver_runs import Hook, run_job


def test_a_sweep_records_everything(db_url: str, small_job: Path) -> None:
    exp, summary = run_job(db_url, small_job)
    store = open_store(db_url)
    runs = store.runs(exp.id)
    # Every run of the experiment (2 sweep points x 2 replicates), each finished once.
    assert len(runs) == 4
    assert sorted(summary.finished) == sorted(r.id for r in runs)
    assert {r.status for r in runs} == {"finished"}
    assert all(r.generation == 12 and r.lease_owner is None for r in runs)
    for run in runs:
        gens = list(store.rows("generations", [run.id]))
        assert [g[1] for g in gens] == list(range(13))
        pop: dict[int, list[tuple[int, bool]]] = {}
        for _, g, _, gid, in_front in store.rows("population", [run.id]):
            pop.setdefault(g, []).append((gid, in_front))
        genomes = {row[1]: row for row in store.rows("genomes", [run.id])}
        assert sorted(genomes) == list(range(len(genomes)))
        for g, members in pop.items():
            assert len(members) == 12
            ids = {gid for gid, _ in members}
            assert ids <= genomes.keys()
            front = {gid for gid, f in members if f}
            assert front and front <= ids
            assert gens[g][5] == members[-1][0]  # best = last in population order
            if g > 0:
                previous_front = {gid for gid, f in pop[g - 1] if f}
                born = {gid for gid in ids if genomes[gid][5] == g}
                assert ids == previous_front | born
                assert all(genomes[gid][3] in previous_front for gid in born)
                assert gens[g][4] == len(born)
        assert summary.genomes > 0
    store.close()


def test_segment_and_generation_units_record_the_same(tmp_path: Path, small_job: Path) -> None:
    a, b = f"sqlite:///{tmp_path / 'a.db'}", f"sqlite:///{tmp_path / 'b.db'}"
    hook_a, hook_b = Hook(), Hook()
    run_job(a, small_job, ["execution.unit=segment"], progress=hook_a)
    run_job(b, small_job, ["execution.unit=generation"], progress=hook_b)
    assert "segments" in hook_a.plan and "chunks" in hook_b.plan
    assert_same_results(a, b)


class WatchedExecutor(InlineExecutor):
    """The inline executor, remembering which generation of which run each unit computes."""

    def __init__(self) -> None:
        super().__init__()
        self.units: list[tuple[int, int]] = []
        """(run id, first generation the unit computes), in submission order."""

    def submit(self, ticket: Ticket) -> Ticket:
        """Note the unit's runs and generation, then run it."""
        unit = ticket.unit
        if isinstance(unit, Chunk):
            self.units.append((unit.run_id, unit.generation))
        elif isinstance(unit, Segment):
            self.units.extend((s.setup.run_id, s.next_generation) for s in unit.states)
        return super().submit(ticket)


def test_a_run_whose_lease_is_taken_stops_at_once(sqlite_url: str, small_job: Path) -> None:
    """Once another driver holds the run, this one records nothing more of it, and computes
    nothing of it beyond the generation it may already have had in flight."""
    store = open_store(sqlite_url)
    stolen: list[GenerationRecord] = []
    executor = WatchedExecutor()
    units_before_the_steal: list[int] = []

    def steal(record: GenerationRecord) -> None:
        thief = SqlStore(sqlite_url)
        thief.release_runs(driver.owner, [record.run_id], "queued")
        assert [r.id for r in thief.claim_runs("thief", limit=1, lease_seconds=600)] == [
            record.run_id
        ]
        stolen.append(record)
        units_before_the_steal.append(len(executor.units))
        thief.close()

    exp, _ = submit(store, load_job(small_job, ["experiment.replicates=1"]))
    hook = Hook(after=3, action=steal)
    driver = Driver(store, executor, progress=hook, execution={"unit": "generation"})
    summary = driver.work(experiment_id=exp.id)
    (taken,) = stolen
    run_id, last = taken.run_id, taken.generation
    assert summary.lost == [run_id]
    (other,) = [r.id for r in store.runs(exp.id) if r.id != run_id]
    assert summary.finished == [other]
    run = store.run(run_id)
    assert run.lease_owner == "thief" and run.status == "running"
    # Nothing of the run was recorded after the steal: the store ends at the stolen generation,
    # and the driver reported no later generation of it.
    assert run.generation == last
    recorded = [int(g[1]) for g in store.rows("generations", [run_id])]  # type: ignore[call-overload]
    assert recorded == list(range(last + 1))
    after = hook.records[hook.records.index(taken) + 1 :]
    assert [r.generation for r in after if r.run_id == run_id] == []
    # Of the run, at most the next generation (the one in flight) was computed after the steal.
    (before,) = units_before_the_steal
    computed_after = {g for r, g in executor.units[before:] if r == run_id}
    assert computed_after <= {last + 1}, computed_after
    assert summary.generations == len(hook.records)
    store.close()


def test_stop_then_resume_equals_an_uninterrupted_run(tmp_path: Path, small_job: Path) -> None:
    straight = f"sqlite:///{tmp_path / 'straight.db'}"
    run_job(straight, small_job, ["execution.unit=generation"])
    broken = f"sqlite:///{tmp_path / 'broken.db'}"
    store = open_store(broken)
    exp, _ = submit(store, load_job(small_job, ["execution.unit=generation"]))
    holder: list[Driver] = []
    driver = Driver(
        store, InlineExecutor(), progress=Hook(after=7, action=lambda r: holder[0].stop())
    )
    holder.append(driver)
    summary = driver.work(experiment_id=exp.id)
    assert summary.stopped and summary.interrupted
    statuses = {r.status for r in store.runs(exp.id)}
    assert "interrupted" in statuses and "running" not in statuses
    assert all(r.lease_owner is None for r in store.runs(exp.id))
    again = Driver(store, InlineExecutor()).work(experiment_id=exp.id, statuses=("interrupted",))
    assert sorted(again.finished) == sorted(summary.interrupted)
    store.close()
    assert_same_results(straight, broken)


FAILING_JOB = """
[experiment]
name = "failing"
seeds = [4, 5]
generations = 8
[family]
name = "counting"
fail_on = 3
[algorithm]
name = "stochastic-pareto"
population = 12
[execution]
unit = "{unit}"
max_attempts = 2
"""


@pytest.mark.parametrize("unit", ["generation", "segment"])
def test_a_genome_whose_evaluation_raises_gets_the_worst_values_and_the_run_goes_on(
    sqlite_url: str, tmp_path: Path, unit: str
) -> None:
    job = write_job(tmp_path, FAILING_JOB.format(unit=unit))
    store = open_store(sqlite_url)
    try:
        exp, _ = submit(store, load_job(job))
        summary = Driver(store, InlineExecutor()).work(experiment_id=exp.id)
        assert summary.failed == [] and len(summary.finished) == 2
        failures = [f for r in store.runs(exp.id) for f in store.rows("failures", [r.id])]
        assert failures, "the job makes genomes with a = 3"
        by_genome: dict[tuple[object, object], list[object]] = {}
        for run_id, generation, genome_id, attempt, worker, error, _at in failures:
            assert generation is not None and worker and attempt is not None
            if genome_id is None:  # the joint batch, before its genomes were tried alone
                assert str(error).startswith("ValueError: cannot evaluate a = 3 (a batch of ")
                continue
            assert error == "ValueError: cannot evaluate a = 3"
            by_genome.setdefault((run_id, genome_id), []).append(attempt)
        # Every bad genome was tried max_attempts times, alone, and counted once.
        assert all(attempts == [1, 2] for attempts in by_genome.values())
        for (run_id, genome_id), _ in by_genome.items():
            (genome,) = store.genomes(int(run_id), [int(genome_id)])  # type: ignore[call-overload]
            assert genome.metrics == {
                "error": math.inf,
                "connections": math.inf,
                "score": -math.inf,
            }
            assert genome.data.startswith(b"3,")
        # The others were evaluated as if nothing had happened: a = 3 never enters a front.
        for run in store.runs(exp.id):
            fronts = {int(r[4]) for r in store.rows("fronts", [run.id])}  # type: ignore[call-overload]
            bad = {int(g) for (r, g) in by_genome if r == run.id}  # type: ignore[call-overload]
            assert not fronts & bad
    finally:
        store.close()


STUB_JOB = """
[experiment]
name = "stub"
seeds = [4, 5]
generations = 20
[family]
name = "counting"
[algorithm]
name = "stochastic-pareto"
population = 12
"""


def test_a_transient_evaluation_failure_changes_nothing_but_is_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    job = write_job(tmp_path, STUB_JOB)
    # No memo (the reference run would fill it) and no cost probe (it would meet the failure).
    overrides = ["execution.cache=false", "execution.unit=segment"]
    reference = f"sqlite:///{tmp_path / 'reference.db'}"
    run_job(reference, job, overrides)
    monkeypatch.setenv(stubs.FLAKY, "8:1")
    flaky = f"sqlite:///{tmp_path / 'flaky.db'}"
    _exp, summary = run_job(flaky, job, overrides)
    assert summary.failed == []
    assert_same_results(reference, flaky)
    store = open_store(flaky)
    try:
        failures = [f for r in store.runs() for f in store.rows("failures", [r.id])]
        # The batch raised once; tried alone, every genome was fine.
        assert len(failures) == 1 and failures[0][3] == 1 and failures[0][2] is None
        assert "OSError: transient failure evaluating a = 8 (a batch of" in failures[0][5]
    finally:
        store.close()


def test_work_that_keeps_raising_fails_its_run_and_only_its_run(
    sqlite_url: str, tmp_path: Path
) -> None:
    job = write_job(
        tmp_path,
        """
        [experiment]
        name = "broken"
        seeds = [1, 2]
        generations = 30
        [family]
        name = "counting"
        [algorithm]
        name = "stochastic-pareto"
        population = 6
        [sweep]
        "family.fail_mutate_on" = [-1000, 7]
        [execution]
        max_attempts = 2
    """,
    )
    store = open_store(sqlite_url)
    try:
        exp, _ = submit(store, load_job(job))
        summary = Driver(store, InlineExecutor()).work(experiment_id=exp.id)
        runs = store.runs(exp.id)
        fine = [r for r in runs if r.point["family.fail_mutate_on"] == -1000]
        assert len(fine) == 2 and {r.status for r in fine} == {"finished"}
        broken = [r for r in runs if r.point["family.fail_mutate_on"] == 7]
        assert broken and all(r.status == "failed" for r in broken)
        assert all("RuntimeError: cannot mutate a = 7" in (r.error or "") for r in broken)
        assert sorted(summary.failed) == sorted(r.id for r in broken)
    finally:
        store.close()


def test_a_dead_holder_is_recognised_and_its_runs_taken_over(
    sqlite_url: str, small_job: Path
) -> None:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    started = psutil.Process(proc.pid).create_time()
    proc.wait()
    dead = Owner(Owner.this_process().host, proc.pid, started, "gone")
    assert holder_is_dead(str(dead))
    assert not holder_is_dead(str(Owner.this_process()))
    assert not holder_is_dead(f"elsewhere:{proc.pid}:{started}:x")

    store = open_store(sqlite_url)
    exp, _ = submit(store, load_job(small_job))
    held = store.claim_runs(str(dead), limit=2, lease_seconds=3600)
    summary = Driver(store, InlineExecutor()).work(experiment_id=exp.id, statuses=("queued",))
    assert {r.id for r in held} <= set(summary.finished)
    assert {r.status for r in store.runs(exp.id)} == {"finished"}
    store.close()


@pytest.mark.parametrize("unit", ["segment", "generation"])
def test_resubmitting_the_same_job_continues_it(
    sqlite_url: str, small_job: Path, unit: str
) -> None:
    run_job(sqlite_url, small_job, [f"execution.unit={unit}"])
    before = dump(sqlite_url)
    _, summary = run_job(sqlite_url, small_job, [f"execution.unit={unit}"])
    assert summary.finished == [] and summary.generations == 0
    assert dump(sqlite_url) == before


@pytest.mark.parametrize("family", ["arrowbot", "grn"])
@pytest.mark.parametrize("algorithm", ["stochastic-pareto", "age-pareto"])
@pytest.mark.parametrize("rng", ["default", "evs-legacy"])
def test_every_algorithm_runs_on_every_family(
    tmp_path: Path, family: str, algorithm: str, rng: str
) -> None:
    job = write_job(
        tmp_path,
        f"""
[experiment]
name = "pair"
rng = "{rng}"
seeds = [11]
generations = 6

[family]
name = "{family}"

[algorithm]
name = "{algorithm}"
population = 12
""",
    )
    url = f"sqlite:///{tmp_path / 'pair.db'}"
    _exp, summary = run_job(url, job)
    assert len(summary.finished) == 1
    store = open_store(url)
    try:
        rows = list(store.rows("generations", [summary.finished[0]]))
        assert [int(r[1]) for r in rows] == list(range(7))  # type: ignore[call-overload]
        assert all(int(r[2]) == 12 for r in rows)  # type: ignore[call-overload]
    finally:
        store.close()


@pytest.mark.parametrize("lease", [math.inf, 1e308 * 10, math.nan, 0.0, -1.0])
def test_a_lease_that_never_expires_or_is_over_at_once_is_refused(
    sqlite_url: str, lease: float
) -> None:
    store = open_store(sqlite_url)
    try:
        with pytest.raises(ValueError, match="lease_seconds must be a positive finite number"):
            Driver(store, InlineExecutor(), lease_seconds=lease)
    finally:
        store.close()
