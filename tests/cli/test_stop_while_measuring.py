"""SIGTERM stops a real `evoplat work --inline` while it measures evaluation cost (the probe
that picks the unit of distribution), and while it evaluates a generation's chunks: the work
in hand is abandoned, every held run is released as interrupted and the exit status is 143.

The family is the slow test stub (tests/stubs.py): each genome takes 20 ms, and every
evaluation call appends a line to the file ``EVOPLAT_STUB_EVALUATING`` names, so the test
signals once the process is evaluating, not after a guessed sleep. Measuring a population of
10,000 such genomes in one batch (as the probe once did, with no look at the stop flag) would
take over 3 minutes, and so would the 200 chunks of one run's generation."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest

from conftest import ROOT, write_job

pytestmark = [pytest.mark.slow]

JOB = """
[experiment]
name = "slow"
seed = 1
replicates = 2
generations = 3

[family]
name = "slow"
seconds_per_genome = 0.02
fail_on = -1000000

[algorithm]
name = "stochastic-pareto"
population = 10000

[execution]
cache = false
"""


def stub_env(mark: Path) -> dict[str, str]:
    """The environment of a subprocess that finds the test families and marks evaluations."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "tests"), *filter(None, [env.get("PYTHONPATH")])]
    )
    env["EVOPLAT_STUB_EVALUATING"] = str(mark)
    return env


def wait_for_lines(path: Path, count: int, proc: subprocess.Popen[str]) -> None:
    """Until ``path`` holds ``count`` lines (the process is evaluating)."""
    deadline = time.monotonic() + 120  # a guard against a hang, not a measurement
    while not path.exists() or len(path.read_text().splitlines()) < count:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the process never started evaluating"
        time.sleep(0.01)


@pytest.mark.parametrize(
    "evaluations",
    [1, 12],
    ids=["while-measuring-cost", "while-evaluating-chunks"],
)
def test_sigterm_stops_work_inline_in_the_probe_and_in_a_generation(
    tmp_path: Path, evoplat_bin: str, evaluations: int
) -> None:
    job = write_job(tmp_path, JOB)
    db = tmp_path / "runs.db"
    mark = tmp_path / "evaluating"
    env = stub_env(mark)
    submitted = subprocess.run(
        [evoplat_bin, "submit", str(job), "--db", str(db)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert submitted.returncode == 0, submitted.stderr
    assert not mark.exists()  # submitting evaluates nothing

    proc = subprocess.Popen(
        [evoplat_bin, "work", "--db", str(db), "--inline", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    # The probe's warm-up is the first evaluation call, its timed batches of 1, 2, 4, ..., 64
    # genomes the next seven (2.5 s); the twelfth call is past the probe, in the first
    # generation's chunks (50 genomes, 1 s each).
    wait_for_lines(mark, evaluations, proc)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "SIGTERM: stopping" in err
    assert "interrupted" in err
    assert "Traceback" not in err
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT status, lease_owner FROM runs").fetchall()
        generations = conn.execute("SELECT count(*) FROM generations").fetchone()[0]
    assert rows == [("interrupted", None), ("interrupted", None)]
    assert generations == 0  # nothing half-written: not one generation was complete
