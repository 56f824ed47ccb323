"""A reduced assembly experiment end to end: scaffolding-lineages on PyBullet through local Ray
(generation units: each generation's simulations split over the workers) into SQLite, killed
with SIGKILL mid-run and resumed with `evoplat resume`; the result equals an uninterrupted
inline run's, genome for genome and lineage for lineage."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results, recorded

pytestmark = [pytest.mark.slow, pytest.mark.ray, pytest.mark.crash]

GENERATIONS = 8
JOB = f"""
[experiment]
name = "assembly-e2e"
seed = 12
replicates = 2
generations = {GENERATIONS}

[family]
name = "assembly"
steps = 80          # short simulations: the test is about the platform, not the physics

[algorithm]
name = "scaffolding-lineages"
population = 6
new_lineage_every = 2
turning = "smooth"

[execution]
unit = "generation"
"""
WRITES = 2 * (GENERATIONS + 1)


def test_killed_on_ray_and_resumed_equals_the_uninterrupted_run(
    tmp_path: Path, evoplat_bin: str
) -> None:
    job = write_job(tmp_path, JOB)
    reference = f"sqlite:///{tmp_path / 'reference.db'}"
    store = open_store(reference)
    exp, _ = submit(store, load_job(job))
    Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    lineages = list(store.rows("lineages", [r.id for r in store.runs(exp.id)]))
    store.close()
    assert len(lineages) >= 2 * 4  # lineage 0 and one every 2 generations, per run

    db = tmp_path / "ray.db"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.Popen(
        [evoplat_bin, "run", str(job), "--db", str(db), "--workers", "2", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
    )
    deadline = time.monotonic() + 300
    while recorded(db) < WRITES // 2:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline, "the run did not get far enough"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 0 < recorded(db) < WRITES
    done = subprocess.run(
        [evoplat_bin, "resume", "--db", str(db), "--workers", "2", "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert recorded(db) == WRITES
    assert_same_results(reference, f"sqlite:///{db}")
