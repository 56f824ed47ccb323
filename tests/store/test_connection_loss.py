"""Postgres sessions that die under a running `evoplat run`: ended just after a generation's
COMMIT landed, or ended every 30 ms whatever they were doing (submitting, claiming, writing,
reading at the end). Every operation is tried again on a new connection, a write whose commit
landed counts as written, and the results equal an undisturbed run's, with exit status 0."""

from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path

import psycopg
import pytest

from evoplat._faults import VARIABLE
from evoplat.store import open_store

from conftest import postgres_base_url, write_job
from dbdump import assert_same_results, undisturbed

pytestmark = pytest.mark.slow

JOB = """
[experiment]
name = "lossy"
seed = 5
replicates = 2
generations = 120

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 16

[sweep]
"family.p_morphology" = [0.0, 0.2]
"""
RUNS = 4


def run_job(evoplat_bin: str, job: Path, url: str, **env: str) -> subprocess.Popen[str]:
    environment = {k: v for k, v in os.environ.items() if k != VARIABLE} | env
    return subprocess.Popen(
        [evoplat_bin, "run", str(job), "--db", url, "--inline", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=environment,
    )


def statuses(url: str) -> list[str]:
    store = open_store(url, initialize=False)
    try:
        return [r.status for r in store.runs()]
    finally:
        store.close()


def test_a_session_ended_just_after_its_commit_counts_as_written(
    tmp_path: Path, evoplat_bin: str, postgres_url: str
) -> None:
    """The bug: the lost connection was taken for a lease problem (the generation was there
    already), the run dropped, and `evoplat run` exited 0."""
    job = write_job(tmp_path, JOB)
    ref = undisturbed(tmp_path, job)
    proc = run_job(evoplat_bin, job, postgres_url, **{VARIABLE: "record:5:disconnect"})
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert "connection was lost after generation" in err  # the fault really happened
    assert "does not follow" not in err and "give up" not in err
    assert statuses(postgres_url) == ["finished"] * RUNS
    assert f"worked {RUNS} runs to the end" in out
    assert_same_results(ref, postgres_url)


class SessionKiller(threading.Thread):
    """Ends every database session of one process, every 30 ms, from outside (psql-style)."""

    def __init__(self, pid: int):
        super().__init__(daemon=True)
        base = postgres_base_url()
        assert base is not None
        self.conninfo = base.replace("postgresql+psycopg://", "postgresql://", 1)
        self.pattern = f"evoplat %:{pid}:%"
        self.ended = 0
        self.done = threading.Event()

    def run(self) -> None:
        with psycopg.connect(self.conninfo, autocommit=True) as conn:
            while not self.done.wait(0.03):
                row = conn.execute(
                    "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                    "WHERE application_name LIKE %s",
                    (self.pattern,),
                ).fetchone()
                self.ended += int(row[0]) if row else 0


def test_sessions_ended_every_30_ms_change_nothing(
    tmp_path: Path, evoplat_bin: str, postgres_url: str
) -> None:
    """Submit, claims, generation writes, heartbeats and the final reads all lose their
    connections again and again: the command still does its whole job, and exits 0."""
    job = write_job(tmp_path, JOB)
    ref = undisturbed(tmp_path, job)
    # The schema first: creating it takes one transaction longer than 30 ms here, which a
    # session ended every 30 ms can never finish.
    upgrade = subprocess.run(
        [evoplat_bin, "db", "upgrade", "--db", postgres_url], capture_output=True, text=True
    )
    assert upgrade.returncode == 0, upgrade.stderr
    proc = run_job(evoplat_bin, job, postgres_url)
    killer = SessionKiller(proc.pid)
    killer.start()
    try:
        out, err = proc.communicate(timeout=900)
    finally:
        killer.done.set()
        killer.join()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert killer.ended >= 20, f"only {killer.ended} sessions were ended: nothing was tested"
    assert statuses(postgres_url) == ["finished"] * RUNS
    assert f"worked {RUNS} runs to the end" in out
    assert_same_results(ref, postgres_url)
