"""Ray workers killed during evaluation: the run completes with the results of an undisturbed
run, and every lost task is recorded (which worker, what Ray said) and done again.

Each victim is caught in the middle of a task and held there (stopped) before it is killed
(tests/ray_workers.py), so every kill loses exactly one task however fast the machine is, and
the run cannot end before the kill.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results, recorded, undisturbed
from ray_workers import descendants, hold_a_busy_worker, kill
from sample_jobs import long_job
from waiting import BACKSTOP, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ray, pytest.mark.crash]

RUNS = 4
GENERATIONS = 100
# Segments of one or two generations of one run whatever the machine's speed: hundreds of
# tasks, so that whenever the next victim is looked for, tasks remain to be caught.
JOB = long_job("workers-die", 3, GENERATIONS, unit="segment", task_seconds=0.001)
KILLS = 3


def test_killed_workers_change_nothing_and_are_recorded(tmp_path: Path, evoplat_bin: str) -> None:
    job = write_job(tmp_path, JOB)
    reference = undisturbed(tmp_path, job)

    db = tmp_path / "disturbed.db"
    out, log = tmp_path / "run.out", tmp_path / "run.log"
    with out.open("w") as stdout, log.open("w") as stderr:
        proc = subprocess.Popen(
            [evoplat_bin, "run", str(job), "--db", str(db), "--quiet", "--workers", "2"],
            stdout=stdout,
            stderr=stderr,
        )
    try:
        # Mid-run: a quarter of the generations recorded, so the lost tasks resume runs from
        # their checkpoints.
        wait_until(
            lambda: recorded(db) >= RUNS * (GENERATIONS + 1) // 4,
            "a quarter of the generations recorded",
            processes=[proc],
            log=log,
        )
        killed: list[int] = []
        for n in range(1, KILLS + 1):
            # The first kills find both workers busy; a later one waits for Ray to start a
            # worker in place of a killed one, and for it to take a task.
            victim = hold_a_busy_worker(
                lambda: descendants(proc.pid),
                f"a Ray worker in the middle of a task (kill {n} of {KILLS})",
                processes=[proc],
                log=log,
            )
            kill(victim)
            killed.append(victim.pid)
        assert proc.wait(timeout=BACKSTOP) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    assert_same_results(reference, f"sqlite:///{db}")
    store = open_store(f"sqlite:///{db}")
    try:
        failures = [f for r in store.runs() for f in store.rows("failures", [r.id])]
    finally:
        store.close()
    # Each kill lost one task (its runs' next segment): recorded per run, then done again. A
    # retry can be killed too (the next kill may find it running): then the same runs record
    # attempt 2, and so on, so each run's attempts at one generation count 1, 2, ...
    assert failures and all(f[2] is None for f in failures), failures
    attempts: dict[tuple[int, int], list[int]] = {}
    for f in failures:
        attempts.setdefault((int(f[0]), int(f[1])), []).append(int(f[3]))
    assert all(sorted(a) == list(range(1, len(a) + 1)) for a in attempts.values()), failures
    assert all(str(f[5]).startswith("WorkerCrashedError: The worker died") for f in failures)
    assert all(f[4] == "a Ray worker that died" for f in failures)  # Ray does not say which
    # Exactly one lost task per kill (each victim was stopped in its task), recorded at once
    # for every run of that task.
    assert len({f[6] for f in failures}) == len(killed) == KILLS, failures
    assert f"worked {RUNS} runs to the end" in out.read_text()
