"""Ray workers killed during evaluation: the run completes with the results of an undisturbed
run, and every lost task is recorded (which worker, what Ray said) and done again."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results

pytestmark = [pytest.mark.slow, pytest.mark.ray, pytest.mark.crash]

JOB = """
[experiment]
name = "workers-die"
seed = 3
replicates = 2
generations = 1200

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 30

[sweep]
"family.p_morphology" = [0.0, 0.2]

[execution]
task_seconds = 0.3
"""

_TASK_TITLES = ("ray::_advance", "ray::_evaluate")


def busy_ray_workers(driver: psutil.Process) -> list[psutil.Process]:
    """Ray worker processes of this driver's local Ray that are executing a task now."""
    found = []
    for proc in driver.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            title = " ".join(proc.cmdline())
            if title.startswith(_TASK_TITLES):
                found.append(proc)
    return found


def test_killed_workers_change_nothing_and_are_recorded(tmp_path: Path, evoplat_bin: str) -> None:
    job = write_job(tmp_path, JOB)
    reference = f"sqlite:///{tmp_path / 'reference.db'}"
    store = open_store(reference)
    exp, _ = submit(store, load_job(job))
    Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    store.close()

    db = tmp_path / "disturbed.db"
    proc = subprocess.Popen(
        [evoplat_bin, "run", str(job), "--db", str(db), "--quiet", "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    driver = psutil.Process(proc.pid)
    killed: list[int] = []
    deadline = time.monotonic() + 120
    while len(killed) < 3 and proc.poll() is None and time.monotonic() < deadline:
        workers = busy_ray_workers(driver)
        if workers:
            victim = workers[0]
            with contextlib.suppress(psutil.Error):
                victim.send_signal(signal.SIGKILL)
                killed.append(victim.pid)
                time.sleep(1.5)
        time.sleep(0.05)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert len(killed) == 3, f"could not kill three busy workers: {killed}"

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
    # At most one lost task per kill (a kill between two tasks loses none), each recorded for
    # every run of its task.
    assert len({f[6] for f in failures}) <= len(killed)
    assert "worked 4 runs to the end" in out
