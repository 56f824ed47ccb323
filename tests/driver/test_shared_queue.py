"""Several `evoplat work` processes sharing one queue (Postgres: FOR UPDATE SKIP LOCKED;
SQLite: one host, the write lock). Runs are spread over the drivers, a run is only ever written
by the driver holding its lease, a killed driver's runs are taken over at once (same host), a
hung driver's runs once its lease has expired - and the hung driver, woken up, writes nothing
more to them. The final database equals an uninterrupted single-driver run.

Only a hung driver's lease is short, and the tests wait for the database to say it has expired;
every other driver's lease is far longer than any test, so that a busy machine, which may delay
a heartbeat by seconds, never takes a run from a driver that is working it. The four-driver
test works the ``synthetic`` family (its evaluations sleep): its drivers use no CPU, and their
runs last long enough for every driver to take its share however slowly they start. The
others work Arrowbot, to compare the take-over of a real family with its undisturbed run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
from collections.abc import Sequence
from pathlib import Path

import psutil
import pytest

from evoplat._faults import VARIABLE
from evoplat.driver import holder_is_dead, submit
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results, query, undisturbed
from sample_jobs import long_job, synthetic_job
from waiting import wait_until

pytestmark = [pytest.mark.slow, pytest.mark.crash]

# A run's 151 generations of 10 genomes slept for 2 ms each: 3 s of sleeping.
SYNTHETIC_JOB = synthetic_job(
    "queue", seed=21, replicates=6, generations=150, cost=0.002, task_seconds=0.2
)
JOB = long_job("queue", 21, 300, 6)
RUNS = 12
LEASE = 3600
"""The lease of a driver that is not hung: it never expires during a test."""
HUNG_LEASE = 10
"""The lease of the driver that will hang: long enough that it is renewed until the driver is
stopped however busy the machine is, and waited for (by the database's clock) after that."""


def holders(url: str) -> dict[int, str | None]:
    store = open_store(url, initialize=False)
    try:
        return {r.id: r.lease_owner for r in store.runs()}
    finally:
        store.close()


def generations(url: str) -> int:
    return int(query(url, "SELECT count(*) FROM generations")[0][0])


def unexpired(url: str, runs: set[int]) -> int:
    """How many of ``runs`` are held under a lease that has not expired by the Postgres
    server's clock (the clock leases are judged by)."""
    ids = ", ".join(str(r) for r in sorted(runs))
    rows = query(
        url,
        "SELECT count(*) FROM runs WHERE status = 'running' AND lease_owner IS NOT NULL "
        f"AND lease_expires_at >= date_part('epoch', clock_timestamp()) AND id IN ({ids})",
    )
    return int(rows[0][0])


def start_driver(
    evoplat_bin: str,
    url: str,
    lease: float = LEASE,
    prefix: Sequence[str] = (),
    **env: str,
) -> subprocess.Popen[str]:
    """``evoplat work`` holding at most 2 runs, under leases of ``lease`` seconds (run by the
    command ``prefix``, if any)."""
    return subprocess.Popen(
        [
            *prefix, evoplat_bin, "work", "--db", url, "--inline", "--quiet",
            "--max-held", "2", "--lease-seconds", str(lease),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **env},
    )  # fmt: skip


def test_four_drivers_one_killed_one_hung(
    tmp_path: Path, evoplat_bin: str, postgres_url: str
) -> None:
    job = write_job(tmp_path, SYNTHETIC_JOB)
    reference = undisturbed(tmp_path, job)
    store = open_store(postgres_url)
    submit(store, load_job(job))
    store.close()

    killed = start_driver(evoplat_bin, postgres_url)
    hung = start_driver(evoplat_bin, postgres_url, lease=HUNG_LEASE)
    drivers = [killed, hung, *(start_driver(evoplat_bin, postgres_url) for _ in range(2))]
    pids = {str(d.pid) for d in drivers}

    def pid_of(owner: str | None) -> str | None:
        return owner.split(":")[1] if owner else None

    try:
        # Every driver takes its share (2 runs each) before anything is disturbed.
        wait_until(
            lambda: {pid_of(o) for o in holders(postgres_url).values()} >= pids,
            "every driver holding runs",
            processes=drivers,
        )
        wait_until(
            lambda: generations(postgres_url) > 0, "a generation recorded", processes=drivers
        )
        killed.send_signal(signal.SIGKILL)
        hung.send_signal(signal.SIGSTOP)
        hung_runs = {r for r, o in holders(postgres_url).items() if pid_of(o) == str(hung.pid)}
        assert hung_runs
        wait_until(
            lambda: unexpired(postgres_url, hung_runs) == 0, "the hung driver's lease to expire"
        )
        # The hung driver's runs go to others now; it is alive. The others take them when they
        # have room (each holds at most 2), if they are still claiming: one more driver is
        # started, so that someone is. A run the hung driver no longer holds has been taken
        # over (and maybe finished and released since): the stopped driver can neither release
        # nor give a run away.
        drivers.append(start_driver(evoplat_bin, postgres_url))
        wait_until(
            lambda: all(pid_of(holders(postgres_url)[r]) != str(hung.pid) for r in hung_runs),
            "the hung driver's runs taken over",
        )
        hung.send_signal(signal.SIGCONT)
        outputs = [d.communicate(timeout=900) for d in drivers]
    finally:
        for d in drivers:  # a stopped driver would hold its database locks for ever
            if d.poll() is None:
                d.send_signal(signal.SIGCONT)
                d.kill()
                d.communicate()
    assert killed.returncode == -signal.SIGKILL
    for d, (_out, err) in zip(drivers[1:], outputs[1:], strict=True):
        assert d.returncode == 0, err
    # Woken up, the hung driver found its runs taken and wrote nothing more to them.
    assert "no longer held by this driver" in outputs[1][1]

    store = open_store(postgres_url, initialize=False)
    try:
        runs = store.runs()
        assert len(runs) == RUNS and {r.status for r in runs} == {"finished"}
    finally:
        store.close()
    assert_same_results(reference, postgres_url)


def test_three_drivers_share_a_sqlite_file_on_one_host(tmp_path: Path, evoplat_bin: str) -> None:
    job = write_job(tmp_path, JOB)
    reference = undisturbed(tmp_path, job)
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    store = open_store(url)
    submit(store, load_job(job))
    store.close()
    drivers = [start_driver(evoplat_bin, url) for _ in range(3)]
    wait_until(lambda: generations(url) > 400, "400 generations recorded", processes=drivers)
    drivers[0].send_signal(signal.SIGKILL)
    outputs = [d.communicate(timeout=300) for d in drivers]
    for d, (_out, err) in zip(drivers[1:], outputs[1:], strict=True):
        assert d.returncode == 0, err
    # The killed driver's runs were left to the others only if they were still claiming; any
    # left over are resumed here, as a user would.
    done = subprocess.run(
        [evoplat_bin, "resume", "--db", url, "--inline", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert_same_results(reference, url)


def test_a_driver_hung_inside_a_write_does_not_block_its_runs(
    tmp_path: Path, evoplat_bin: str, postgres_url: str
) -> None:
    """A driver stopped (SIGSTOP) in the middle of a generation's write holds no lock on its
    run (the write and its COMMIT are one pipeline), so once its lease has expired another
    driver takes the run over - while it is still stopped. Woken, it finds the run taken."""
    one_run = JOB.replace("replicates = 6", "replicates = 1").replace("[0.0, 0.2]", "[0.2]")
    job = write_job(tmp_path, one_run)
    reference = undisturbed(tmp_path, job)
    store = open_store(postgres_url)
    submit(store, load_job(job))
    store.close()
    hung = start_driver(evoplat_bin, postgres_url, lease=HUNG_LEASE, **{VARIABLE: "record:50:stop"})
    taker = None
    try:
        wait_until(
            lambda: psutil.Process(hung.pid).status() == psutil.STATUS_STOPPED,
            "the driver stopped inside its 50th generation's write",
            processes=[hung],
        )
        # Once its lease has expired, nothing keeps the run from another driver: it holds no
        # lock (the write and its COMMIT are one pipeline, and the pipeline was not sent).
        wait_until(lambda: unexpired(postgres_url, {1}) == 0, "the hung driver's lease to expire")
        taker = start_driver(evoplat_bin, postgres_url)
        _out, err = taker.communicate(timeout=300)
        assert taker.returncode == 0, err
        # Taken over and finished while the hung driver was still stopped.
        store = open_store(postgres_url, initialize=False)
        try:
            assert [r.status for r in store.runs()] == ["finished"]
        finally:
            store.close()
        hung.send_signal(signal.SIGCONT)
        _out, hung_err = hung.communicate(timeout=120)
    finally:
        for proc in (hung, taker):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.communicate()
    assert hung.returncode == 0, hung_err
    assert "no longer held by this driver" in hung_err
    store = open_store(postgres_url, initialize=False)
    try:
        assert {r.status for r in store.runs()} == {"finished"}
    finally:
        store.close()
    assert_same_results(reference, postgres_url)


NAMESPACED = ("unshare", "--pid", "--fork", "--kill-child", "--mount-proc")
"""A command in a pid namespace of its own, on this host (as in a container that shares the
host's name: ``docker run --network host``, Kubernetes ``hostNetwork``)."""


def test_drivers_in_two_pid_namespaces_of_one_host_take_none_of_each_others_runs(
    tmp_path: Path, evoplat_bin: str, db_url: str
) -> None:
    """Two drivers on one host name, one of them in another pid namespace: neither takes the
    other's runs for those of a dead driver (a pid means another process, or none, in the
    other namespace), `evoplat status` shows none of their runs interrupted, and both end
    with the results of an undisturbed run."""
    if shutil.which("unshare") is None or subprocess.run([*NAMESPACED, "true"]).returncode:
        pytest.skip("needs unshare and the right to make a pid namespace (root)")
    job = write_job(tmp_path, JOB)
    reference = undisturbed(tmp_path, job)
    store = open_store(db_url)
    submit(store, load_job(job))
    store.close()
    drivers = [
        start_driver(evoplat_bin, db_url),
        start_driver(evoplat_bin, db_url, prefix=NAMESPACED),
    ]

    def pids_holding() -> set[str]:
        return {o.split(":")[1] for o in holders(db_url).values() if o}

    try:
        wait_until(lambda: len(pids_holding()) == 2, "both drivers holding runs", processes=drivers)
        # Judged from this process (outside the namespace), as `status` and `delete` judge.
        held = [o for o in holders(db_url).values() if o]
        judged_dead = [o for o in held if holder_is_dead(o)]
        shown = subprocess.run(
            [evoplat_bin, "status", "--db", db_url, "--runs", "--json"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        outputs = [d.communicate(timeout=900) for d in drivers]
    finally:
        for d in drivers:
            if d.poll() is None:
                d.kill()
                d.communicate()
    for d, (_out, err) in zip(drivers, outputs, strict=True):
        assert d.returncode == 0, err
        assert "no longer held by this driver" not in err
    assert judged_dead == [], held
    assert shown.returncode == 0, shown.stderr
    assert "interrupted" not in {r["status"] for r in json.loads(shown.stdout)}
    store = open_store(db_url, initialize=False)
    try:
        runs = store.runs()
        assert len(runs) == RUNS and {r.status for r in runs} == {"finished"}
    finally:
        store.close()
    assert_same_results(reference, db_url)
