"""Drivers whose clocks disagree still agree on which lease has expired: on Postgres, leases
are set and judged by the database server's clock. (SQLite is a file on one host: one clock.)"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from evoplat.driver import submit
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from sample_jobs import long_job
from waiting import wait_until

JOB = long_job("skew", 11, 600, 1)
AHEAD = 120.0

SITECUSTOMIZE = f"""
import time

_real_time = time.time
time.time = lambda: _real_time() + {AHEAD}  # this process's clock runs {AHEAD:.0f} s ahead
"""


def test_a_clock_ahead_takes_no_live_lease_in_the_store(
    tmp_path: Path, postgres_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = open_store(postgres_url)
    try:
        submit(store, load_job(write_job(tmp_path, JOB)))
        held = store.claim_runs("healthy:1:1.00:a", limit=2, lease_seconds=30)
        assert len(held) == 2
        real = time.time
        monkeypatch.setattr(time, "time", lambda: real() + AHEAD)
        taken = store.claim_runs("skewed:2:2.00:b", limit=2, lease_seconds=30, expired=True)
        assert taken == []
        assert all(r.lease_owner == "healthy:1:1.00:a" for r in store.runs())
        # The server's clock is what the lease was set by: it is not expired by it either.
        assert all(r.lease_expires_at is not None for r in store.runs())
        assert all(r.lease_expires_at > store.clock() for r in store.runs())  # type: ignore[operator]
    finally:
        store.close()


@pytest.mark.slow
def test_a_driver_whose_clock_runs_ahead_leaves_a_healthy_drivers_runs_alone(
    tmp_path: Path, evoplat_bin: str, postgres_url: str
) -> None:
    job = write_job(tmp_path, JOB)
    store = open_store(postgres_url)
    submit(store, load_job(job))
    command = [evoplat_bin, "work", "--db", postgres_url, "--inline", "--quiet"]
    healthy = subprocess.Popen(
        [*command, "--lease-seconds", "20"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(
            lambda: all(r.status == "running" and r.generation for r in store.runs()),
            "the healthy driver to be running every run past generation 0",
            processes=[healthy],
        )
        assert healthy.poll() is None, "the healthy driver finished too soon to test anything"
        owner = {r.lease_owner for r in store.runs()}
        skewed_site = tmp_path / "skewed"
        skewed_site.mkdir()
        (skewed_site / "sitecustomize.py").write_text(SITECUSTOMIZE)
        skewed = subprocess.run(
            command,
            capture_output=True,
            text=True,
            timeout=300,
            env={
                **os.environ,
                "PYTHONPATH": os.pathsep.join([str(skewed_site), os.environ.get("PYTHONPATH", "")]),
            },
        )
        assert skewed.returncode == 0, skewed.stderr
        assert "clock is 120 s ahead of the database server's" in skewed.stderr
        assert "worked" not in skewed.stdout
        assert {r.lease_owner for r in store.runs() if r.status == "running"} <= owner
        _out, err = healthy.communicate(timeout=600)
    finally:
        if healthy.poll() is None:
            healthy.kill()
            healthy.communicate()
        store.close()
    assert healthy.returncode == 0, err
    assert "no longer held" not in err
    store = open_store(postgres_url, initialize=False)
    try:
        assert [r.status for r in store.runs()] == ["finished", "finished"]
    finally:
        store.close()
