"""Postgres sessions that die under a running `evoplat run`: ended just after a generation's
COMMIT landed, or ended again and again whatever they were doing (submitting, claiming, writing,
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

from conftest import write_job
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


KILLS_PER_STEP = 3
"""Times the killer ends the process's sessions before it waits for the process to get one
step further (an operation needs a session that lives to its end, and on a loaded machine an
operation may take longer than any fixed interval): the run gets through however slow."""


class SessionKiller(threading.Thread):
    """Ends every database session of one process from outside (psql-style), whatever they
    are doing, every 30 ms - but at most :data:`KILLS_PER_STEP` times in a row before the
    database shows that the process has done one more thing (created its experiment, claimed
    or released a run, written a generation, sent a heartbeat)."""

    def __init__(self, pid: int, url: str):
        super().__init__(daemon=True)
        self.conninfo = url.replace("postgresql+psycopg://", "postgresql://", 1)
        self.pattern = f"evoplat %:{pid}:%"
        self.ended = 0
        self.done = threading.Event()

    def run(self) -> None:
        with psycopg.connect(self.conninfo, autocommit=True) as conn:
            step = None
            kills = 0
            while not self.done.wait(0.03):
                now = conn.execute(
                    "SELECT (SELECT count(*) FROM experiments), "
                    "(SELECT count(*) FROM generations), "
                    "(SELECT md5(coalesce(string_agg(r::text, ',' ORDER BY r.id), '')) "
                    "FROM runs r)"
                ).fetchone()
                if now != step:
                    step, kills = now, 0
                if kills >= KILLS_PER_STEP:
                    continue
                row = conn.execute(
                    "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                    "WHERE application_name LIKE %s",
                    (self.pattern,),
                ).fetchone()
                ended = int(row[0]) if row else 0
                if ended:
                    self.ended += ended
                    kills += 1


def test_sessions_ended_again_and_again_change_nothing(
    tmp_path: Path, evoplat_bin: str, postgres_url: str
) -> None:
    """Submit, claims, generation writes, heartbeats and the final reads all lose their
    connections again and again: the command still does its whole job, and exits 0."""
    job = write_job(tmp_path, JOB)
    ref = undisturbed(tmp_path, job)
    # The schema first: the killer reads the tables it makes.
    upgrade = subprocess.run(
        [evoplat_bin, "db", "upgrade", "--db", postgres_url], capture_output=True, text=True
    )
    assert upgrade.returncode == 0, upgrade.stderr
    proc = run_job(evoplat_bin, job, postgres_url)
    killer = SessionKiller(proc.pid, postgres_url)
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
