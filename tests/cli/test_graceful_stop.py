"""Ctrl-C (SIGINT) and SIGTERM stop a real `evoplat run` cleanly: the generation in flight is
abandoned, every held run is released and marked interrupted, the exit status says which
signal, the message says how many runs were interrupted and which command resumes them - and
that command, run as printed, gives the uninterrupted results.

The signal is sent once the run has recorded a few generations. So that the run is then still
far from its end however fast or busy the machine is, two of the three runs work the
``synthetic`` family, whose evaluations sleep a set time; one works Arrowbot, so that resuming
a real family is compared with its uninterrupted run too (its remaining work is seconds of
computing, and a busy machine only makes that longer)."""

from __future__ import annotations

import re
import shlex
import signal
import sqlite3
import subprocess
from collections.abc import Callable
from pathlib import Path

import psutil
import pytest

from conftest import write_job
from dbdump import assert_same_results, recorded, undisturbed
from sample_jobs import long_job, synthetic_job
from waiting import wait_until

pytestmark = [pytest.mark.slow]

JOBS = {
    # 4 runs of 61 generations, 10 genomes a generation slept for 2 ms each: about 5 s of
    # sleeping inline, 2.5 s on two workers, far longer than the few generations waited for.
    "synthetic": synthetic_job(
        "stop", seed=8, replicates=2, generations=60, cost=0.002, task_seconds=0.2
    ),
    # 4 runs of 201 generations of 30 genomes: about 3 s of computing on an idle core here.
    "arrowbot": long_job("stop", 8, 200, task_seconds=0.2),
}
RUNS = 4
STOP_AFTER = RUNS
"""Generations recorded before the signal is sent: the stopped runs have results to resume
from."""
STOPPED = re.compile(
    r"^stopped: (\d+) runs interrupted, (\d+) finished; continue with: (.*)$", re.MULTILINE
)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], str]:
    """The URL of the uninterrupted results of ``JOBS[family]``, computed once per family."""
    made: dict[str, str] = {}

    def of(family: str) -> str:
        if family not in made:
            folder = tmp_path_factory.mktemp(f"stop-reference-{family}")
            made[family] = undisturbed(folder, write_job(folder, JOBS[family]))
        return made[family]

    return of


def gone(processes: list[psutil.Process]) -> bool:
    """Whether every one of ``processes`` has exited (a zombie counts as exited)."""
    for process in processes:
        try:
            if process.is_running() and process.status() != psutil.STATUS_ZOMBIE:
                return False
        except psutil.NoSuchProcess:
            pass
    return True


@pytest.mark.parametrize(
    "signum, executor, family",
    [
        (signal.SIGINT, "inline", "synthetic"),
        (signal.SIGTERM, "inline", "arrowbot"),
        (signal.SIGTERM, "ray", "synthetic"),
    ],
    ids=["SIGINT-inline", "SIGTERM-inline-arrowbot", "SIGTERM-ray"],
)
def test_a_signal_stops_cleanly_and_resume_finishes(
    reference: Callable[[str], str],
    tmp_path: Path,
    evoplat_bin: str,
    signum: signal.Signals,
    executor: str,
    family: str,
) -> None:
    job = write_job(tmp_path, JOBS[family])
    expected = reference(family)

    db = tmp_path / "stopped.db"
    log = tmp_path / "run.log"
    where = ["--inline"] if executor == "inline" else ["--workers", "2"]
    with log.open("w") as stderr:
        proc = subprocess.Popen(
            [evoplat_bin, "run", str(job), "--db", str(db), "--quiet", *where],
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            text=True,
        )
    try:
        wait_until(
            lambda: recorded(db) >= STOP_AFTER,
            f"{STOP_AFTER} generations recorded",
            processes=[proc],
            log=log,
        )
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signum)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = log.read_text()
    assert proc.returncode == (130 if signum == signal.SIGINT else 143), err
    assert "Traceback" not in err

    # Nothing is held any more, and every unfinished run is interrupted (none "running").
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT status, lease_owner FROM runs").fetchall()
    assert all(owner is None for _status, owner in rows)
    statuses = [status for status, _ in rows]
    assert set(statuses) <= {"interrupted", "finished"}
    assert "interrupted" in statuses

    # The message counts the runs as the database has them, and names this database.
    stopped = STOPPED.search(err)
    assert stopped, err
    assert int(stopped[1]) == statuses.count("interrupted"), err
    assert int(stopped[2]) == statuses.count("finished"), err
    resume = shlex.split(stopped[3])
    assert resume == ["evoplat", "resume", "--db", f"sqlite:///{db}"], err

    # The driver's Ray went with it.
    wait_until(lambda: gone(children), "the stopped driver's child processes to exit")

    done = subprocess.run(
        [evoplat_bin, *resume[1:], "--quiet", "--inline"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert_same_results(expected, f"sqlite:///{db}")
