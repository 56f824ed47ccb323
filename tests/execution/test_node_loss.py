"""A Ray node that disappears mid-run: the run continues on the remaining nodes and completes
with the results of an undisturbed run (see node_loss.py, run in a process of its own)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import ROOT, write_job
from dbdump import assert_same_results

pytestmark = [pytest.mark.slow, pytest.mark.ray, pytest.mark.crash]

JOB = """
[experiment]
name = "node-loss"
seed = 9
replicates = 3
generations = 600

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


def test_removing_a_node_mid_run_changes_nothing(tmp_path: Path) -> None:
    job = write_job(tmp_path, JOB)
    reference = f"sqlite:///{tmp_path / 'reference.db'}"
    store = open_store(reference)
    exp, _ = submit(store, load_job(job))
    Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    store.close()

    url = f"sqlite:///{tmp_path / 'cluster.db'}"
    done = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "execution" / "node_loss.py"), str(job), url],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {**report, "finished": 6, "failed": 0}
    assert report["removed_at"] < 6 * 601, "the node was removed after the job had ended"
    assert_same_results(reference, url)
    store = open_store(url)
    try:
        failures = [f for r in store.runs() for f in store.rows("failures", [r.id])]
    finally:
        store.close()
    # The tasks in flight on the lost node were recorded and done again elsewhere.
    assert failures and all(f[2] is None for f in failures), failures
