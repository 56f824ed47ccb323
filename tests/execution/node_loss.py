"""Run by tests/execution/test_node_loss.py in a process of its own: a job on a Ray cluster of
three worker nodes (ray.cluster_utils.Cluster, all on 127.0.0.1), one of which is lost -
its raylet and worker processes killed, not drained - while the job runs.

The lost node is one caught running a task, held there (its worker stopped in the task, see
tests/ray_workers.py) until it is lost: the loss loses that task for certain, and cannot come
after the job has ended, however fast the machine is.

Usage (tests/ on the path, for the helpers): PYTHONPATH=tests python node_loss.py JOB.toml
DATABASE_URL
"""

from __future__ import annotations

import json
import sys
import threading
from typing import Any

import psutil
import ray
import sqlalchemy as sa
from ray._private import ray_constants
from ray.cluster_utils import Cluster

from evoplat.driver import Driver, WorkSummary, submit
from evoplat.execution._ray import RayExecutor, _loopback_only
from evoplat.jobs import load_job
from evoplat.store import open_store

from ray_workers import hold_a_busy_worker
from waiting import BACKSTOP, wait_until


def processes(node: Any) -> list[psutil.Process]:
    """The worker processes of this Ray node (children of its raylet)."""
    (raylet,) = node.all_processes[ray_constants.PROCESS_TYPE_RAYLET]
    try:
        return list(psutil.Process(raylet.process.pid).children(recursive=True))
    except psutil.Error:
        return []


def lose(cluster: Cluster, node: Any) -> None:
    """The node disappears at once, as a machine that loses power: its worker processes are
    killed together with its raylet (removing the raylet alone lets a running task finish
    and send its result straight to the driver)."""
    victims = processes(node)
    for proc in victims:
        try:
            proc.kill()
        except psutil.Error:
            continue
    cluster.remove_node(node, allow_graceful=False)


def recorded_generations(url: str) -> int:
    """Generations the job has recorded so far."""
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return int(conn.execute(sa.text("SELECT count(*) FROM generations")).scalar_one())
    finally:
        engine.dispose()


def main() -> None:
    job, url = sys.argv[1], sys.argv[2]
    _loopback_only(True)
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "node_ip_address": "127.0.0.1", "include_dashboard": False},
        enable_token_auth=False,
    )
    try:
        report = lose_a_busy_node(cluster, job, url)
    finally:
        ray.shutdown()
        cluster.shutdown()  # also when the run failed: no Ray process outlives this one
    print(json.dumps(report))


def lose_a_busy_node(cluster: Cluster, job: str, url: str) -> dict[str, int]:
    """Work ``job`` into ``url`` on three new nodes of ``cluster``, losing the one seen running
    a task once a quarter of the job's generations are recorded; what came of it."""
    nodes = [cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1") for _ in range(3)]
    cluster.wait_for_nodes()
    cluster.connect()
    executor = RayExecutor(address=cluster.address)
    store = open_store(url)
    spec = load_job(job)
    exp, _ = submit(store, spec)
    total = len(store.runs(exp.id)) * (int(spec.experiment["generations"]) + 1)
    driver = Driver(store, executor)
    summaries: list[WorkSummary] = []
    worker = threading.Thread(target=lambda: summaries.append(driver.work(experiment_id=exp.id)))
    worker.start()

    def driving() -> None:
        """Fail the wait at once when the driver has ended (its thread is no process that
        wait_until could watch)."""
        assert worker.is_alive(), "the driver ended first"

    def quarter_recorded() -> bool:
        if recorded_generations(url) >= total // 4:
            return True
        driving()
        return False

    def nodes_processes() -> list[psutil.Process]:
        driving()
        return [proc for node in nodes for proc in processes(node)]

    try:
        wait_until(quarter_recorded, f"a quarter of the job's {total} generations recorded")
        held = hold_a_busy_worker(nodes_processes, "a node to run a task")
        (busy,) = [node for node in nodes if held in processes(node)]
        removed_at = recorded_generations(url)
        lose(cluster, busy)
        worker.join(timeout=BACKSTOP)
        (summary,) = summaries
    finally:
        if worker.is_alive():  # a wait failed: stop the driver before its store is closed
            driver.stop()
            worker.join(timeout=BACKSTOP)
        executor.close()
        store.close()
    return {
        "finished": len(summary.finished),
        "failed": len(summary.failed),
        "generations": total,
        "removed_at": removed_at,
    }


if __name__ == "__main__":
    main()
