"""``evoplat delete``, ``rename`` and ``requeue`` on a real SQLite file, through the real app
(and, for the confirmation, the installed console script on a terminal)."""

from __future__ import annotations

import os
import pty
import select
import sqlite3
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from evoplat.driver import Owner
from evoplat.families import load_family
from evoplat.store import open_store

from conftest import write_job
from console_script import assert_one_error_line, cli, evoplat_exe
from dbdump import assert_same_results, dump, undisturbed

JOB = """
[experiment]
name = "counting"
seeds = [1, 2, 3]
generations = 8

[family]
name = "counting"

[algorithm]
name = "stochastic-pareto"
population = 6
"""

FLAKY_JOB = """
[experiment]
name = "flaky"
seeds = [1, 2]
generations = 12

[family]
name = "slow"
seconds_per_genome = 0.002

[algorithm]
name = "stochastic-pareto"
population = 6

[execution]
max_attempts = 2
task_seconds = 0.001
"""
"""Each generation of a run takes about 12 ms, so that each task advances one run by one
generation: a failure leaves every run with the generations recorded before it."""


def ok(*args: str) -> str:
    out = cli(*args)
    assert out.code == 0, out
    return out.stdout


@pytest.fixture
def db(tmp_path: Path) -> str:
    return str(tmp_path / "manage.db")


@pytest.fixture
def job(tmp_path: Path) -> Path:
    return write_job(tmp_path, JOB)


@pytest.fixture
def two(db: str, job: Path) -> str:
    """A database with two finished experiments of the same job: "counting" and "gone"."""
    ok("run", str(job), "--db", db, "--inline", "-q")
    ok("run", str(job), "--db", db, "--inline", "-q", "--name", "gone")
    return db


def rows_of_runs(db: str, run_ids: list[int]) -> dict[str, int]:
    """Rows that name one of ``run_ids``, per table and view of the SQLite file."""
    marks = ",".join("?" * len(run_ids))
    found = {}
    with sqlite3.connect(db) as conn:
        names = [
            n
            for (n,) in conn.execute(
                "SELECT name FROM sqlite_master WHERE type IN ('table', 'view')"
            )
        ]
        for name in names:
            columns = {row[1] for row in conn.execute(f"PRAGMA table_info({name})")}
            column = "id" if name == "runs" else "run_id" if "run_id" in columns else None
            if column is None:
                continue
            query = f"SELECT count(*) FROM {name} WHERE {column} IN ({marks})"
            found[name] = conn.execute(query, run_ids).fetchone()[0]
    return found


def run_ids(db: str, experiment: str) -> list[int]:
    store = open_store(db, initialize=False)
    try:
        return [r.id for r in store.runs(store.experiment(experiment).id)]
    finally:
        store.close()


def hold_a_run(db: str, experiment: str) -> int:
    """Claim one queued run of the experiment as a live driver would: this process (alive) is
    its lease owner and the lease lasts ten minutes."""
    store = open_store(db, initialize=False)
    try:
        exp = store.experiment(experiment)
        (run,) = store.claim_runs(
            str(Owner.this_process()), limit=1, lease_seconds=600, experiment_id=exp.id
        )
        return run.id
    finally:
        store.close()


# -- delete ----------------------------------------------------------------------------------


def test_delete_with_yes_leaves_nothing_of_it_and_the_other_experiment_as_it_was(
    two: str,
) -> None:
    kept = dump(f"sqlite:///{two}", "counting")
    ids = run_ids(two, "gone")
    before = rows_of_runs(two, ids)
    assert all(before[t] for t in ("runs", "genomes", "generations", "checkpoints", "fronts"))

    out = ok("delete", "gone", "--db", two, "--yes")

    assert out.startswith(f'deleted experiment "gone" (id 2) from sqlite:///{two}: 3 runs, 27')
    assert "27 generations (with their populations and fronts)" in out
    assert "3 checkpoints" in out and " genomes, " in out
    assert rows_of_runs(two, ids) == dict.fromkeys(before, 0)
    with sqlite3.connect(two) as conn:
        assert conn.execute("SELECT name FROM experiments").fetchall() == [("counting",)]
    assert dump(f"sqlite:///{two}", "counting") == kept
    assert_one_error_line(cli("status", "--db", two, "--experiment", "gone"), 2, "no experiment")
    assert_one_error_line(cli("delete", "gone", "--db", two, "-y"), 2, "no experiment 'gone'")


def test_delete_by_id(two: str) -> None:
    out = ok("delete", "1", "--db", two, "-y")
    assert out.startswith('deleted experiment "counting" (id 1)')
    assert run_ids(two, "gone")


def test_delete_off_a_terminal_without_yes_is_refused(two: str) -> None:
    line = assert_one_error_line(
        cli("delete", "gone", "--db", two), 2, "not on a terminal", "--yes", '"gone" (id 2)'
    )
    assert f"evoplat delete gone --yes --db 'sqlite:///{two}'" in line
    assert run_ids(two, "gone")


def _on_a_terminal(args: list[str], answer: str) -> tuple[int, str]:
    """The console script with a terminal for its input and output: waits for its question,
    answers it, and returns its exit status and everything it wrote."""
    exe = evoplat_exe()
    leader, follower = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"} | {"COLUMNS": "300"}
    proc = subprocess.Popen([exe, *args], stdin=follower, stdout=follower, stderr=follower, env=env)
    os.close(follower)
    seen = b""
    answered = False
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([leader], [], [], 0.5)
            if ready:
                try:
                    chunk = os.read(leader, 4096)
                except OSError:  # the process ended and closed the terminal
                    break
                if not chunk:
                    break
                seen += chunk
            if not answered and b"[y/N]" in seen:
                os.write(leader, answer.encode() + b"\n")
                answered = True
            if proc.poll() is not None and not ready:
                break
        code = proc.wait(timeout=60)
    finally:
        os.close(leader)
        if proc.poll() is None:
            proc.kill()
    return code, seen.decode(errors="replace").replace("\r\n", "\n")


@pytest.mark.slow
def test_delete_asks_on_a_terminal(two: str) -> None:
    code, text = _on_a_terminal(["delete", "gone", "--db", two], "n")
    assert 'delete experiment "gone" (id 2): 3 runs, ' in text and " genomes? [y/N]" in text
    assert code == 1 and "error: nothing deleted" in text, text
    assert run_ids(two, "gone")
    code, text = _on_a_terminal(["delete", "gone", "--db", two], "y")
    assert code == 0 and 'deleted experiment "gone" (id 2)' in text, text
    with sqlite3.connect(two) as conn:
        assert conn.execute("SELECT name FROM experiments").fetchall() == [("counting",)]


def test_a_missing_database_is_not_created(tmp_path: Path) -> None:
    missing = tmp_path / "missing.db"
    for args in (["delete", "x", "-y"], ["rename", "x", "y"], ["requeue", "x"]):
        assert_one_error_line(cli(*args, "--db", str(missing)), 2, "no database at")
    assert list(tmp_path.iterdir()) == []


def test_unknown_experiment(two: str) -> None:
    for args in (["delete", "nope", "-y"], ["rename", "nope", "new"], ["requeue", "nope"]):
        assert_one_error_line(cli(*args, "--db", two), 2, "no experiment 'nope'")


# -- refused while a live driver holds a run --------------------------------------------------


def test_every_command_is_refused_while_a_live_driver_holds_a_run(db: str, job: Path) -> None:
    ok("submit", str(job), "--db", db)
    held = hold_a_run(db, "counting")
    before = dump(f"sqlite:///{db}")
    for args in (
        ["delete", "counting", "--yes"],
        ["delete", "counting"],  # refused before asking
        ["rename", "counting", "other"],
        ["requeue", "counting", "--interrupted"],
    ):
        assert_one_error_line(
            cli(*args, "--db", db),
            2,
            f'experiment "counting" (id 1): run {held} is held by a live driver (pid '
            f"{os.getpid()} on ",
            "stop it",
        )
    assert dump(f"sqlite:///{db}") == before


# -- rename ----------------------------------------------------------------------------------


def test_rename_then_the_old_name_is_unknown(two: str, job: Path) -> None:
    out = ok("rename", "counting", "renamed", "--db", two)
    assert out == f'renamed experiment "counting" (id 1) to "renamed" in sqlite:///{two}\n'
    assert_one_error_line(
        cli("status", "--db", two, "--experiment", "counting"), 2, "no experiment 'counting'"
    )
    assert_one_error_line(cli("rename", "counting", "again", "--db", two), 2, "no experiment")
    assert "renamed (experiment 1)" in ok("status", "--db", two, "--experiment", "renamed")
    # As if the job had been submitted under the new name: submitting it so finds it.
    again = ok("submit", str(job), "--db", two, "--name", "renamed")
    assert again.startswith('experiment "renamed" (id 1) was submitted before: 3 finished')
    # The old name is free for a new experiment.
    assert ok("submit", str(job), "--db", two).startswith('queued experiment "counting" (id 3)')


def test_rename_to_a_taken_or_bad_name_is_one_line(two: str) -> None:
    assert_one_error_line(
        cli("rename", "counting", "gone", "--db", two),
        2,
        'an experiment named "gone" already exists',
    )
    assert_one_error_line(cli("rename", "counting", "12", "--db", two), 2, "all digits")
    assert_one_error_line(cli("rename", "counting", "", "--db", two), 2, "non-empty")
    assert "has that name already" in ok("rename", "gone", "gone", "--db", two)
    assert run_ids(two, "counting") and run_ids(two, "gone")


# -- requeue ---------------------------------------------------------------------------------


@contextmanager
def mutation_broken_after(calls: int) -> Iterator[None]:
    """The slow family's mutation raises after ``calls`` calls, in this process, until the
    block ends (a bug that is then fixed): runs fail after recording some generations."""
    family: Any = load_family("slow")
    mutate = family.mutate
    made = [0]

    def broken(*args: Any) -> Any:
        made[0] += 1
        if made[0] > calls:
            raise RuntimeError("a bug in mutation")
        return mutate(*args)

    family.mutate = broken
    try:
        yield
    finally:
        del family.mutate


def test_requeued_failed_runs_finish_as_if_they_never_failed(tmp_path: Path, db: str) -> None:
    job = write_job(tmp_path, FLAKY_JOB, "flaky.toml")
    with mutation_broken_after(30):
        failed = cli("run", str(job), "--db", db, "--inline", "-q")
    assert failed.code == 1 and "2 runs failed" in failed.stderr, failed
    store = open_store(db, initialize=False)
    try:
        runs = store.runs()
        assert {r.status for r in runs} == {"failed"}
        assert all(r.error and "a bug in mutation" in r.error for r in runs)
        stopped_at = {r.id: r.generation for r in runs}
    finally:
        store.close()
    # Each run recorded some generations first (it continues from a checkpoint), none all.
    assert all(g is not None and g < 12 for g in stopped_at.values()), stopped_at
    assert max(g or 0 for g in stopped_at.values()) >= 1, stopped_at

    out = ok("requeue", "flaky", "--db", db)

    assert out.splitlines() == [
        'requeued 2 runs of experiment "flaky" (id 1) (runs 1, 2): 2 will continue from their '
        "last checkpoint",
        f"work on them with: evoplat work --experiment flaky --db 'sqlite:///{db}'",
    ]
    store = open_store(db, initialize=False)
    try:
        runs = store.runs()
        assert {(r.status, r.error, r.finished_at) for r in runs} == {("queued", None, None)}
        assert {r.id: r.generation for r in runs} == stopped_at
    finally:
        store.close()
    assert "nothing to requeue" in ok("requeue", "flaky", "--db", db)

    worked = ok("work", "--db", db, "--experiment", "flaky", "--inline", "-q")

    assert worked.startswith("worked 2 runs to the end")
    assert_same_results(undisturbed(tmp_path, job), f"sqlite:///{db}")


def test_requeue_interrupted_runs_only_with_the_option(db: str, job: Path) -> None:
    ok("submit", str(job), "--db", db)
    store = open_store(db, initialize=False)
    try:
        (run,) = store.claim_runs("a-driver", limit=1, lease_seconds=600)
        store.release_runs("a-driver", [run.id], "interrupted")
    finally:
        store.close()
    out = ok("requeue", "counting", "--db", db)
    assert out == (
        'nothing to requeue in experiment "counting" (id 1): 1 interrupted, 2 queued '
        "(--interrupted requeues interrupted runs too)\n"
    )
    out = ok("requeue", "counting", "--interrupted", "--db", db)
    assert out.startswith(
        f'requeued 1 run of experiment "counting" (id 1) (run {run.id}): 1 will start from the '
        "beginning\n"
    )
    assert "work on them with: evoplat work --experiment counting --db" in out
    assert ok("work", "--db", db, "--inline", "-q").startswith("worked 3 runs to the end")
