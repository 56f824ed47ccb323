"""Run by tests/execution/test_node_loss.py in a process of its own: a job on a Ray cluster of
three worker nodes (ray.cluster_utils.Cluster, all on 127.0.0.1), one of which is removed -
killed, not drained - while the job runs.

Usage: python node_loss.py JOB.toml DATABASE_URL
"""

from __future__ import annotations

import json
import sys
import threading
import time

import ray
from ray.cluster_utils import Cluster

from evoplat.driver import Driver, submit
from evoplat.execution._ray import RayExecutor, _loopback_only
from evoplat.jobs import load_job
from evoplat.store import open_store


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
    watcher = open_store(url)
    deadline = time.monotonic() + 120
    while int(watcher.execute_raw_for_tests("SELECT count(*) FROM generations")[0][0]) < 1500:
        assert time.monotonic() < deadline, "the job did not get far enough"
        time.sleep(0.05)
    cluster.remove_node(nodes[0], allow_graceful=False)
    removed_at = int(watcher.execute_raw_for_tests("SELECT count(*) FROM generations")[0][0])
    watcher.close()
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
