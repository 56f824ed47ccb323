"""A Ray node that disappears mid-run: the run continues on the remaining nodes and completes
with the results of an undisturbed run (see node_loss.py, run in a process of its own)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from evoplat.store import open_store

from conftest import ROOT, write_job
from dbdump import assert_same_results, undisturbed
from sample_jobs import long_job
from waiting import BACKSTOP

pytestmark = [pytest.mark.slow, pytest.mark.ray, pytest.mark.crash]

# Segments of one or two generations of one run whatever the machine's speed: hundreds of
# tasks, so that a task is running whenever a node is looked for.
JOB = long_job("node-loss", 9, 100, 3, unit="segment", task_seconds=0.001)


def test_removing_a_node_mid_run_changes_nothing(tmp_path: Path) -> None:
    job = write_job(tmp_path, JOB)
    reference = undisturbed(tmp_path, job)

    url = f"sqlite:///{tmp_path / 'cluster.db'}"
    tests = str(ROOT / "tests")  # node_loss.py imports the tests' helpers
    path = os.pathsep.join([tests, *filter(None, [os.environ.get("PYTHONPATH")])])
    done = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "execution" / "node_loss.py"), str(job), url],
        capture_output=True,
        text=True,
        timeout=2 * BACKSTOP,
        env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "PYTHONPATH": path},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {**report, "finished": 6, "failed": 0, "generations": 6 * 101}
    assert report["removed_at"] < report["generations"], "the node was lost after the job ended"
    assert_same_results(reference, url)
    store = open_store(url)
    try:
        failures = [f for r in store.runs() for f in store.rows("failures", [r.id])]
    finally:
        store.close()
    # The task in flight on the lost node was recorded and done again elsewhere.
    assert failures and all(f[2] is None for f in failures), failures
    lost = ("NodeDiedError: ", "WorkerCrashedError: ")  # whichever Ray notices first
    assert all(str(f[5]).startswith(lost) for f in failures), failures
