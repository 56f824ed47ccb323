"""Ctrl-C (SIGINT) and SIGTERM stop a real `evoplat run` cleanly: the generation in flight is
abandoned, every held run is released and marked interrupted, the exit status says which
signal, the message says how to resume - and resuming gives the uninterrupted results."""

from __future__ import annotations

import signal
import sqlite3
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
from dbdump import assert_same_results, recorded

pytestmark = [pytest.mark.slow]

JOB = """
[experiment]
name = "stop"
seed = 8
replicates = 2
generations = 700

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 30

[sweep]
"family.p_morphology" = [0.0, 0.2]

[execution]
task_seconds = 0.2
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> str:
    folder = tmp_path_factory.mktemp("stop-reference")
    url = f"sqlite:///{folder / 'reference.db'}"
    store = open_store(url)
    exp, _ = submit(store, load_job(write_job(folder, JOB)))
    Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    store.close()
    return url


@pytest.mark.parametrize(
    "signum, executor",
    [(signal.SIGINT, "inline"), (signal.SIGTERM, "inline"), (signal.SIGTERM, "ray")],
    ids=["SIGINT-inline", "SIGTERM-inline", "SIGTERM-ray"],
)
def test_a_signal_stops_cleanly_and_resume_finishes(
    reference: str, tmp_path: Path, evoplat_bin: str, signum: signal.Signals, executor: str
) -> None:
    job = write_job(tmp_path, JOB)

    db = tmp_path / "stopped.db"
    where = ["--inline"] if executor == "inline" else ["--workers", "2"]
    proc = subprocess.Popen(
        [evoplat_bin, "run", str(job), "--db", str(db), "--quiet", *where],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while recorded(db) < 600:
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline
        time.sleep(0.02)
    children = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(signum)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == (130 if signum == signal.SIGINT else 143), err
    assert f"continue with: evoplat resume --db {db}" in err or "evoplat resume --db" in err
    assert "runs interrupted" in err or "run interrupted" in err
    assert "Traceback" not in err

    # Nothing is held any more, and every unfinished run is interrupted (none "running").
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT status, lease_owner FROM runs").fetchall()
    assert all(owner is None for _status, owner in rows)
    assert {status for status, _ in rows} <= {"interrupted", "finished"}
    assert "interrupted" in {status for status, _ in rows}
    # The driver's Ray went with it.
    time.sleep(1.0)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]

    done = subprocess.run(
        [evoplat_bin, "resume", "--db", str(db), "--quiet", "--inline"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert_same_results(reference, f"sqlite:///{db}")
