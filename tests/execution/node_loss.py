"""Run by tests/execution/test_node_loss.py in a process of its own: a job on a Ray cluster of
three worker nodes (ray.cluster_utils.Cluster, all on 127.0.0.1), one of which is lost -
its raylet and worker processes killed, not drained - while the job runs.

Usage: python node_loss.py JOB.toml DATABASE_URL
"""

from __future__ import annotations

import contextlib
import json
import sys
import threading
import time
from typing import Any

import psutil
import ray
import sqlalchemy as sa
from ray._private import ray_constants
from ray.cluster_utils import Cluster

from evoplat.driver import Driver, submit
from evoplat.execution._ray import RayExecutor, _loopback_only
from evoplat.jobs import load_job
from evoplat.store import open_store

_TASK_TITLES = ("ray::_advance", "ray::_evaluate")


def processes(node: Any) -> list[psutil.Process]:
    """The worker processes of this Ray node (children of its raylet)."""
    (raylet,) = node.all_processes[ray_constants.PROCESS_TYPE_RAYLET]
    try:
        return list(psutil.Process(raylet.process.pid).children(recursive=True))
    except psutil.Error:
        return []


def working(node: Any) -> bool:
    """Whether a worker process of this Ray node runs a task now."""
    for proc in processes(node):
        with contextlib.suppress(psutil.Error):
            if " ".join(proc.cmdline()).startswith(_TASK_TITLES):
                return True
    return False


def lose(cluster: Cluster, node: Any) -> None:
    """The node disappears at once, as a machine that loses power: its worker processes are
    killed together with its raylet (removing the raylet alone lets a running task finish
    and send its result straight to the driver)."""
    victims = processes(node)
    for proc in victims:
        with contextlib.suppress(psutil.Error):
            proc.kill()
    cluster.remove_node(node, allow_graceful=False)


def recorded_generations(url: str) -> int:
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
    nodes = [cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1") for _ in range(3)]
    cluster.wait_for_nodes()
    cluster.connect()
    executor = RayExecutor(address=cluster.address)
    store = open_store(url)
    exp, _ = submit(store, load_job(job))
    driver = Driver(store, executor)
    summaries = []
    worker = threading.Thread(target=lambda: summaries.append(driver.work(experiment_id=exp.id)))
    worker.start()
    deadline = time.monotonic() + 120
    while recorded_generations(url) < 900:  # of 6 x 601
        assert time.monotonic() < deadline, "the job did not get far enough"
        time.sleep(0.05)
    # Remove a node that is working a task right now, so that work is lost for certain.
    busy: list[Any] = []
    while not busy:
        assert time.monotonic() < deadline, "no node was seen working a task"
        busy = [node for node in nodes if working(node)]
        time.sleep(0.01)
    lose(cluster, busy[0])
    removed_at = recorded_generations(url)
    worker.join(timeout=300)
    (summary,) = summaries
    executor.close()
    store.close()
    ray.shutdown()
    cluster.shutdown()
    print(
        json.dumps(
            {
                "finished": len(summary.finished),
                "failed": len(summary.failed),
                "removed_at": removed_at,
            }
        )
    )


if __name__ == "__main__":
    main()
