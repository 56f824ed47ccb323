"""One job submitted many times at the same moment (a job array that starts `evoplat run JOB`
on many nodes at once) gives one experiment, and every driver works on it - on a new database
too, whose schema the first process creates while the others wait."""

from __future__ import annotations

import subprocess
import threading
from pathlib import Path

import pytest

from evoplat.driver import submit
from evoplat.jobs import load_job
from evoplat.records import ExperimentRecord
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results, undisturbed

JOB = """
[experiment]
name = "array"
seed = 3
replicates = 3
generations = 40

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 12

[sweep]
"family.p_morphology" = [0.0, 0.2]
"""
RUNS = 6
AT_ONCE = 12


def at_once(commands: list[list[str]]) -> list[subprocess.CompletedProcess[str]]:
    """Start every command without waiting, then wait for them all (they race from the start:
    each spends its first second importing, so their database work overlaps)."""
    procs = [
        subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for c in commands
    ]
    done = []
    for command, proc in zip(commands, procs, strict=True):
        out, err = proc.communicate(timeout=600)
        done.append(subprocess.CompletedProcess(command, proc.returncode, out, err))
    return done


def experiments(url: str) -> list[ExperimentRecord]:
    store = open_store(url, initialize=False)
    try:
        return store.experiments()
    finally:
        store.close()


@pytest.mark.slow
def test_simultaneous_cli_submissions_make_one_experiment(
    tmp_path: Path, evoplat_bin: str, db_url: str
) -> None:
    job = write_job(tmp_path, JOB)
    results = at_once([[evoplat_bin, "submit", str(job), "--db", db_url]] * AT_ONCE)
    for r in results:
        assert r.returncode == 0, r.stderr
    assert sum("queued experiment" in r.stdout for r in results) == 1
    assert sum("was submitted before" in r.stdout for r in results) == AT_ONCE - 1
    (exp,) = experiments(db_url)
    assert exp.name == "array" and exp.run_counts == {"queued": RUNS}


def test_simultaneous_api_submissions_make_one_experiment(tmp_path: Path, db_url: str) -> None:
    """Threads, each with its own store, released together by a barrier."""
    open_store(db_url).close()  # (the schema: its creation is raced by the CLI test)
    spec = load_job(write_job(tmp_path, JOB))
    barrier = threading.Barrier(AT_ONCE)
    outcomes: list[tuple[int, bool] | BaseException] = []
    lock = threading.Lock()

    def one() -> None:
        store = open_store(db_url)
        try:
            barrier.wait()
            exp, created = submit(store, spec)
            outcome: tuple[int, bool] | BaseException = (exp.id, created)
        except BaseException as exc:
            outcome = exc
        finally:
            store.close()
        with lock:
            outcomes.append(outcome)

    threads = [threading.Thread(target=one) for _ in range(AT_ONCE)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    errors = [o for o in outcomes if isinstance(o, BaseException)]
    assert not errors, errors[0]
    assert len({o[0] for o in outcomes if isinstance(o, tuple)}) == 1
    assert sum(1 for o in outcomes if isinstance(o, tuple) and o[1]) == 1
    (exp,) = experiments(db_url)
    assert exp.run_counts == {"queued": RUNS}


def test_a_different_job_under_the_same_name_is_still_refused(tmp_path: Path, db_url: str) -> None:
    """The re-check after a lost race compares the jobs: another job is not that experiment."""
    store = open_store(db_url)
    try:
        submit(store, load_job(write_job(tmp_path, JOB)))
        other = load_job(write_job(tmp_path, JOB.replace("seed = 3", "seed = 4"), "other.toml"))
        with pytest.raises(Exception, match=r"already exists .* with a different job"):
            submit(store, other)
    finally:
        store.close()


@pytest.mark.slow
def test_a_job_array_of_runs_gives_one_experiment_that_all_work_on(
    tmp_path: Path, evoplat_bin: str, db_url: str
) -> None:
    job = write_job(tmp_path, JOB)
    ref = undisturbed(tmp_path, job)
    command = [evoplat_bin, "run", str(job), "--db", db_url, "--inline", "--quiet"]
    results = at_once([command] * 3)
    for r in results:
        assert r.returncode == 0, r.stderr
        assert "already exists" not in r.stderr
    (record,) = experiments(db_url)
    assert record.run_counts == {"finished": RUNS}
    assert_same_results(ref, db_url)
