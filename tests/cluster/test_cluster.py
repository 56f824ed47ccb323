"""evoplat on a cluster of hosts: the driver, the Ray head, the workers and the database are
different hosts talking over a network (tests/cluster/conftest.py), started with the commands
of docker-compose.yml. A sweep submitted from one host and worked by two drivers equals the
same sweep run inline on SQLite, row for row, also when a worker host's network is cut, when
a driver is cut off from the database for longer than its lease, and when the database server
restarts mid-run."""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from evoplat._faults import VARIABLE

from cluster_commands import service_command, shell_steps
from namespace_cluster import (  # noqa: F401
    DRIVERS,
    Cluster,
    cluster_factory,
    cluster_fixture,
    namespace_hosts,
    shared_folder,
)
from netns_hosts import network
from ray_workers import busy_ray_workers
from sample_jobs import long_job

pytestmark = [pytest.mark.slow, pytest.mark.crash, pytest.mark.cluster]

RUNS = 4
LEASE = "6"
# Longer than any wait while generation writes are held (Cluster.generation_writes_held), in
# which heartbeats wait too: no lease may expire then, or a claim would end the holder's sessions.
HELD_LEASE = "1800"


def job(folder: Path, name: str, seed: int, generations: int = 300) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(long_job(name, seed, generations, task_seconds=0.3).lstrip())
    return path


def reference(evoplat_bin: str, job_file: Path) -> str:
    """The job run inline on SQLite, in this test's own process space."""
    url = f"sqlite:///{job_file.parent / 'reference.db'}"
    done = subprocess.run(
        [evoplat_bin, "run", str(job_file), "--inline", "--quiet", "--db", url],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return url


def finished(cluster: Cluster, drivers: list[subprocess.Popen[str]], seconds: float = 600) -> None:
    """Wait for ``drivers`` (driver1's, then driver2's) to exit, and assert they exited
    cleanly; one exiting with an error fails the wait at once."""
    named = dict(zip(DRIVERS, drivers, strict=False))

    def over() -> bool:
        codes = [proc.poll() for proc in drivers]
        return None not in codes or any(code not in (None, 0) for code in codes)

    try:
        cluster.wait("the drivers to finish", over, seconds)
    except AssertionError as error:
        working = [name for name, proc in named.items() if proc.poll() is None]
        raise AssertionError(
            f"{error}: still working: {', '.join(working)}\n"
            + "\n".join(f"--- {name}:\n{said(cluster, name)}" for name in working)
        ) from None
    for name, proc in named.items():
        assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{said(cluster, name)}"


def two_drivers_holding_runs(
    cluster: Cluster, experiment: str, env: dict[str, str] | None = None
) -> list[subprocess.Popen[str]]:
    """driver1 and driver2 working ``experiment`` (at most 2 runs each, with ``env`` added to
    their environment), both holding runs.
    Without a gate, whichever attaches first could finish its runs and take the others
    before the other attached. So they start while no generation can be written: neither can
    end a run, each takes a share, and the writes go on once both hold runs."""
    with cluster.generation_writes_held():
        drivers = [
            cluster.work(name, "--max-held", "2", "--lease-seconds", HELD_LEASE, env=env)
            for name in DRIVERS
        ]
        cluster.wait(
            "both drivers to hold runs",
            lambda: set(held_by(cluster, experiment).values()) == set(DRIVERS),
            processes=drivers,
        )
    return drivers


def said(cluster: Cluster, driver: str) -> str:
    """What a driver wrote, but for all progress lines except the last three."""
    lines = cluster.log(f"work-{driver}").read_text().splitlines()
    progress = [i for i, line in enumerate(lines) if " generations (" in line]
    keep = set(progress[-3:])
    return "\n".join(line for i, line in enumerate(lines) if i not in progress or i in keep)


def recorded(cluster: Cluster, experiment: str) -> int:
    rows = cluster.query(
        "SELECT count(*) FROM generations g JOIN runs r ON r.id = g.run_id "
        f"JOIN experiments e ON e.id = r.experiment_id WHERE e.name = '{experiment}'"
    )
    return int(rows[0][0])  # type: ignore[call-overload]


@pytest.mark.parametrize("address", ["ray-head:6379", "auto"])
def test_a_driver_on_a_host_that_is_not_a_ray_node_is_told_how_to_attach(
    cluster: Cluster, shared: Path, address: str
) -> None:
    """A Ray driver talks to the raylet of its own host: from a host that has not joined the
    cluster, Ray would wait a minute (or crash); evoplat says at once what to do."""
    cluster.evoplat("submit", str(job(shared, f"attach-{address[:4]}", seed=1, generations=2)))
    try:
        done = cluster["postgres"].run(
            ["evoplat", "work", "--ray-address", address], env=cluster.env, check=False,
            timeout=60,
        )  # fmt: skip
    finally:
        cluster.evoplat("delete", f"attach-{address[:4]}", "--yes")
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "this host is not a node of the Ray cluster" in lines[0]
    assert "--num-cpus=0" in lines[0] and "--ray-address auto" in lines[0]
    assert "ray://" in lines[0]
    assert cluster.env["RAY_AUTH_TOKEN"] not in done.stderr + done.stdout


@pytest.mark.usefixtures("namespace_hosts")
def test_a_cluster_without_cpus_is_waited_for_saying_so_then_given_up_on() -> None:
    """A head and a driver node without CPUs (the workers not yet joined, or unable to reach
    the head) would take the work and never start it, saying nothing - what a 0-CPU driver
    node with ``auto`` hung on when its workers could not resolve the head's name. evoplat
    says it is waiting for a worker, goes on when one joins, and gives up with one line after
    EVOPLAT_WAIT_FOR_WORKERS. (A network of its own: the module's cluster has workers.)"""
    token = {"RAY_AUTH_TOKEN": secrets.token_hex(32)}
    with network(["ray-head", "driver", "worker"]) as net:
        logs = net.shared
        job_file = job(logs, "cpuless", seed=2, generations=3)
        head = [w for w in service_command("ray-head") if not w.startswith("--dashboard")]
        started = net["ray-head"].popen(head, log=logs / "head.log", env=token)
        net.wait_for("the head to start",
                     lambda: "Ray runtime started" in (logs / "head.log").read_text(),
                     processes=[started])  # fmt: skip
        join, work = shell_steps(service_command("driver"))
        net["driver"].run(join, env=token)
        run = ["evoplat", "run", str(job_file), *work[2:], "--quiet"]
        db = f"sqlite:///{logs / 'cpuless.db'}"
        given_up = net["driver"].run(
            [*run, "--db", db], check=False, env={**token, "EVOPLAT_WAIT_FOR_WORKERS": "2"}
        )
        assert given_up.returncode != 0
        assert "has no CPUs yet: waiting up to 2 s" in given_up.stderr
        last = given_up.stderr.strip().splitlines()[-1]
        assert "no Ray worker joined the cluster in 2 s" in last, given_up.stderr

        waiting = net["driver"].popen([*run, "--db", db], log=logs / "waiting.log", env=token)
        net.wait_for("the driver to wait",
                     lambda: "no CPUs yet" in (logs / "waiting.log").read_text(),
                     processes=[waiting, started])  # fmt: skip
        worker = net["worker"].popen(
            service_command("ray-worker"), log=logs / "worker.log", env=token
        )
        net.wait_for("the driver to finish", lambda: waiting.poll() is not None,
                     processes=[started, worker])  # fmt: skip
        assert waiting.returncode == 0, (logs / "waiting.log").read_text()


def test_a_sweep_worked_by_two_drivers_equals_it_run_inline(
    cluster: Cluster, shared: Path, evoplat_bin: str
) -> None:
    job_file = job(shared, "sweep", seed=31)
    expected = reference(evoplat_bin, job_file)
    cluster.evoplat("submit", str(job_file), host="driver2")
    drivers = two_drivers_holding_runs(cluster, "sweep")  # fails unless both hold runs
    finished(cluster, drivers)
    cluster.same_results(expected, "sweep")


def test_a_driver_cut_off_from_the_database_past_its_lease_loses_its_runs_and_nothing_else(
    cluster: Cluster, shared: Path, evoplat_bin: str
) -> None:
    """driver1 holds every run; its host is cut off from the database host (a blackhole route:
    what it sends there is lost) until its leases have expired and driver2 has taken the runs.
    Back on the network, driver1's late write is refused; the runs end as if undisturbed."""
    job_file = job(shared, "cutoff", seed=32, generations=400)
    expected = reference(evoplat_bin, job_file)
    cluster.evoplat("submit", str(job_file))
    # driver1 stops itself (SIGSTOP) inside its write of the 21st generation, before its
    # COMMIT: 20 are recorded, no run can have ended (each has 401), and the cut comes while
    # it is stopped, so every run is still running when it is cut off, however fast it is.
    stop_at = RUNS * 5 + 1
    first = cluster.work(
        "driver1", "--max-held", str(RUNS), "--lease-seconds", LEASE,
        env={VARIABLE: f"record:{stop_at}:stop"},
    )  # fmt: skip
    cluster.wait(
        "driver1 to stop in a generation's write",
        lambda: stopped_driver(cluster, "driver1") is not None,
        processes=[first],
    )
    stopped = stopped_driver(cluster, "driver1")
    assert stopped is not None
    assert len(held_by(cluster, "cutoff")) == RUNS
    assert recorded(cluster, "cutoff") == stop_at - 1
    postgres = cluster["postgres"].address
    cluster["driver1"].run(["ip", "route", "add", "blackhole", f"{postgres}/32"])
    os.kill(stopped, signal.SIGCONT)
    try:
        cluster.wait(
            "driver1's leases to expire",
            lambda: expired_leases(cluster, "cutoff") == RUNS,
            processes=[first],
        )
        second = cluster.work("driver2", "--max-held", str(RUNS), "--lease-seconds", LEASE)
        # Held by driver2, or already finished: by driver2, as driver1 cannot commit while it
        # is cut off (driver2 may finish them all between two looks on a fast machine).
        cluster.wait(
            "driver2 to take the runs",
            lambda: taken_by(cluster, "cutoff", "driver2") == RUNS,
            processes=[first, second],
        )
    finally:
        cluster["driver1"].run(["ip", "route", "del", "blackhole", f"{postgres}/32"])
    finished(cluster, [first, second])
    late = cluster.log("work-driver1").read_text()
    assert "no longer held by this driver" in late, said(cluster, "driver1")
    cluster.same_results(expected, "cutoff")
    assert failures(cluster, "cutoff") == 0


def test_the_database_restarting_mid_run_is_waited_for(
    cluster: Cluster, shared: Path, evoplat_bin: str
) -> None:
    """The database server stops (a fast shutdown: every session ended) and starts again
    while two drivers write; they wait for it and go on, and nothing is half-written."""
    job_file = job(shared, "restart", seed=33)
    expected = reference(evoplat_bin, job_file)
    cluster.evoplat("submit", str(job_file))
    # Each driver stops itself (SIGSTOP) inside its write of its 11th generation, before its
    # COMMIT: it holds at most 2 runs of 301 generations, so neither can have ended a run,
    # and the server stops while both are in the middle of a write, however fast they are.
    stop_at = 2 * 5 + 1
    drivers = two_drivers_holding_runs(cluster, "restart", env={VARIABLE: f"record:{stop_at}:stop"})
    cluster.wait(
        "both drivers to stop in a generation's write",
        lambda: all(stopped_driver(cluster, name) is not None for name in DRIVERS),
        processes=drivers,
    )
    stopped = [stopped_driver(cluster, name) for name in DRIVERS]
    before = recorded(cluster, "restart")
    assert before == 2 * (stop_at - 1), before
    cluster.stop_postgres()
    try:
        for pid in stopped:
            assert pid is not None
            os.kill(pid, signal.SIGCONT)
        cluster.wait(
            "both drivers to notice the database is gone",
            lambda: all(noticed_database_gone(cluster, name) for name in DRIVERS),
            processes=drivers,
        )
    finally:
        cluster.start_postgres()
    assert all(d.poll() is None for d in drivers), "a driver gave up while the database restarted"
    finished(cluster, drivers)
    assert recorded(cluster, "restart") > before
    cluster.same_results(expected, "restart")


def noticed_database_gone(cluster: Cluster, driver: str) -> bool:
    said = cluster.log(f"work-{driver}").read_text()
    return "trying again" in said or "heartbeat failed" in said


def test_a_worker_host_cut_off_mid_run_changes_nothing_but_is_recorded(
    cluster: Cluster, shared: Path, evoplat_bin: str
) -> None:
    """worker2's cable is pulled while it evaluates: Ray declares the node dead, the drivers
    record the lost work as failures and do it again on worker1, and the runs end as if
    undisturbed."""
    job_file = job(shared, "workerloss", seed=34)
    expected = reference(evoplat_bin, job_file)
    cluster.evoplat("submit", str(job_file))
    drivers = [cluster.work(name, "--max-held", "2") for name in DRIVERS]
    cluster.wait("generations recorded", lambda: recorded(cluster, "workerloss") >= RUNS * 2,
                 processes=drivers)  # fmt: skip
    cluster.wait("worker2 to evaluate", lambda: evaluating(cluster, "worker2"),
                 processes=[*drivers, cluster.ray["worker2"]])  # fmt: skip
    cluster.broken = True  # the next test gets a new cluster
    cluster["worker2"].link(up=False)
    cut = time.monotonic()
    finished(cluster, drivers)
    print(f"drivers done {time.monotonic() - cut:.0f} s after the cut")  # shown with -s
    cluster.same_results(expected, "workerloss")
    lost = cluster.query(
        "SELECT f.worker, f.error FROM evaluation_failures f JOIN runs r ON r.id = f.run_id "
        "JOIN experiments e ON e.id = r.experiment_id WHERE e.name = 'workerloss'"
    )
    assert lost, "the lost work was not recorded"
    address = cluster["worker2"].address
    assert all(address in str(worker) for worker, _ in lost), lost


def held_by(cluster: Cluster, experiment: str, host: str = "driver2") -> dict[int, str]:
    """Running runs of ``experiment`` and the host of the driver holding each (asked from
    ``host``)."""
    rows = cluster.query(
        "SELECT r.id, r.lease_owner FROM runs r JOIN experiments e ON e.id = r.experiment_id "
        f"WHERE e.name = '{experiment}' AND r.status = 'running'",
        host=host,
    )
    return {int(run): str(owner).split(":", 1)[0] for run, owner in rows if owner}  # type: ignore[call-overload]


def taken_by(cluster: Cluster, experiment: str, driver: str) -> int:
    """How many runs of ``experiment`` are finished or held by the driver on host ``driver``
    (asked from that host)."""
    rows = cluster.query(
        "SELECT count(*) FROM runs r JOIN experiments e ON e.id = r.experiment_id "
        f"WHERE e.name = '{experiment}' AND (r.status = 'finished' OR "
        f"(r.status = 'running' AND r.lease_owner LIKE '{driver}:%'))",
        host=driver,
    )
    return int(rows[0][0])  # type: ignore[call-overload]


def expired_leases(cluster: Cluster, experiment: str) -> int:
    rows = cluster.query(
        "SELECT count(*) FROM runs r JOIN experiments e ON e.id = r.experiment_id "
        f"WHERE e.name = '{experiment}' AND r.status = 'running' "
        "AND r.lease_expires_at < date_part('epoch', clock_timestamp())",
        host="driver2",
    )
    return int(rows[0][0])  # type: ignore[call-overload]


def failures(cluster: Cluster, experiment: str) -> int:
    rows = cluster.query(
        "SELECT count(*) FROM evaluation_failures f JOIN runs r ON r.id = f.run_id "
        f"JOIN experiments e ON e.id = r.experiment_id WHERE e.name = '{experiment}'"
    )
    return int(rows[0][0])  # type: ignore[call-overload]


def stopped_driver(cluster: Cluster, name: str) -> int | None:
    """The pid of host ``name``'s ``evoplat work`` if it is stopped (SIGSTOP), else None."""
    for pid in cluster[name].pids():
        with contextlib.suppress(psutil.Error):
            process = psutil.Process(pid)
            if "work" in process.cmdline() and process.status() == psutil.STATUS_STOPPED:
                return pid
    return None


def evaluating(cluster: Cluster, name: str) -> bool:
    """Whether a Ray worker process of host ``name`` runs an evaluation task now."""
    return bool(busy_ray_workers(cluster[name].pids()))
