"""Exact resume after a real SIGKILL of a real driver process (`evoplat run` on local Ray)."""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import subprocess
from pathlib import Path

import psutil
import pytest

from conftest import write_job
from dbdump import assert_same_results, undisturbed
from sample_jobs import long_job
from waiting import wait_until

pytestmark = [pytest.mark.slow, pytest.mark.crash]

JOB = long_job("crash", 5, 600, task_seconds=0.2)

# The same in evs-legacy mode: the original server's MT19937 stream and ids.
LEGACY_JOB = JOB.replace("seed = 5\nreplicates = 2", 'rng = "evs-legacy"\nseeds = [46900213, 5]')
assert LEGACY_JOB != JOB

# GRN with P&TSM, whose state holds every genome's age, and P&CC, in evs-legacy mode.
GRN_JOB = """
[experiment]
name = "crash-grn"
rng = "evs-legacy"
seeds = [3, 4]
generations = 600

[family]
name = "grn"
size = 10
modularity = "best"

[algorithm]
name = "age-pareto"
population = 30

[sweep]
"family.initial" = ["random", "sparse"]

[execution]
task_seconds = 0.2
"""

JOBS = {"default": JOB, "evs-legacy": LEGACY_JOB, "grn": GRN_JOB}
TOTAL = 4 * 601


def recorded(db: Path) -> int:
    """Generations recorded so far, over every run (read while the run writes)."""
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
            row = conn.execute("SELECT coalesce(sum(generation + 1), 0) FROM runs").fetchone()
    except sqlite3.OperationalError:
        return 0
    return int(row[0])


def kill_tree(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL the driver itself (nothing gets to clean up), then whatever it left behind."""
    try:
        children = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        children = []
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for child in children:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.kill()
    psutil.wait_procs(children, timeout=60)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    folders = {name: tmp_path_factory.mktemp(name) for name in JOBS}
    return {
        name: undisturbed(folder, write_job(folder, JOBS[name])) for name, folder in folders.items()
    }


@pytest.mark.parametrize(
    "fraction, job_name",
    [(0.1, "default"), (0.9, "default"), (0.4, "evs-legacy"), (0.6, "grn")],
)
def test_sigkill_then_resume_equals_the_uninterrupted_run(
    reference: dict[str, str], tmp_path: Path, evoplat_bin: str, fraction: float, job_name: str
) -> None:
    job = write_job(tmp_path, JOBS[job_name])
    db = tmp_path / "crash.db"
    # A lease of a day: the resume below can only finish if it sees at once that the holder
    # is dead (same host), whatever the machine's speed; no clock is read to show it.
    log = tmp_path / "run.log"
    with log.open("wb") as err:
        proc = subprocess.Popen(
            [
                evoplat_bin, "run", str(job), "--db", str(db), "--quiet", "--workers", "2",
                "--lease-seconds", "86400",
            ],
            stdout=subprocess.DEVNULL,
            stderr=err,
        )  # fmt: skip
    # The wait ends at once if the driver exits; its backstop is the resume's, against a hang
    # only: with the cores busy, 90% of this job has taken longer than the default 300 s.
    wait_until(
        lambda: recorded(db) >= fraction * TOTAL,
        f"{fraction:.0%} of the generations recorded",
        1800,
        processes=[proc],
        log=log,
        interval=0.02,
    )
    kill_tree(proc)
    at_kill = recorded(db)
    assert 0 < at_kill < TOTAL, "killed too late: the run had finished"

    status = subprocess.run(
        [evoplat_bin, "status", "--db", str(db), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert '"interrupted"' in status.stdout and '"running"' not in status.stdout

    resumed = subprocess.run(
        [evoplat_bin, "resume", "--db", str(db), "--quiet", "--workers", "2"],
        capture_output=True,
        text=True,
        timeout=1800,  # against a hang only: the dead driver's lease would last a day
    )
    assert resumed.returncode == 0, resumed.stderr
    assert recorded(db) == TOTAL
    assert_same_results(reference[job_name], f"sqlite:///{db}")
