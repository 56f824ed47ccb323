"""A reduced assembly experiment on local Ray with 1 and 2 workers, and what that says about 16
and 400 cores.

The job: scaffolding-lineages on the assembly family with full 1040-step simulations, 4 runs,
population 16, 5 generations, generation units (each generation's simulations split into
chunks over the workers), into a fresh SQLite file. Each worker count runs in a process of its
own (Ray starts once per process). Reported: wall time of the work (Ray already started),
evaluations per second, the speed-up of 2 workers against 1, the compute the tasks reported,
and Ray's own cost per task, measured in the same process with trivial tasks.

Run: .venv/bin/python benchmarks/assembly_scaling.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

JOB = """
[experiment]
name = "assembly-scaling"
seed = 31
replicates = 4
generations = 5

[family]
name = "assembly"

[algorithm]
name = "scaffolding-lineages"
population = 16
new_lineage_every = 2

[execution]
unit = "generation"
cache = false
"""


def child(workers: int) -> None:
    import ray

    from evoplat.driver import Driver, submit
    from evoplat.execution._ray import RayExecutor
    from evoplat.jobs import load_job
    from evoplat.store import open_store

    with tempfile.TemporaryDirectory() as tmp:
        job = Path(tmp) / "job.toml"
        job.write_text(JOB)
        executor = RayExecutor(num_cpus=workers)
        store = open_store(f"sqlite:///{tmp}/scaling.db")
        exp, _ = submit(store, load_job(job))
        start = time.perf_counter()
        summary = Driver(store, executor).work(experiment_id=exp.id)
        wall = time.perf_counter() - start
        store.close()

        @ray.remote
        def nothing() -> None:
            return None

        ray.get([nothing.remote() for _ in range(50)])  # warm
        t0 = time.perf_counter()
        for _ in range(50):
            ray.get(nothing.remote())
        alone = (time.perf_counter() - t0) / 50
        t0 = time.perf_counter()
        ray.get([nothing.remote() for _ in range(1000)])
        in_flight = (time.perf_counter() - t0) / 1000
        executor.close()
    print(
        json.dumps(
            {
                "workers": workers,
                "wall": wall,
                "evaluations": summary.evaluations,
                "tasks": summary.tasks,
                "task_seconds": summary.task_seconds,
                "record_seconds": summary.record_seconds,
                "alone": alone,
                "in_flight": in_flight,
            }
        )
    )


def main() -> None:
    results = {}
    for workers in (1, 2):
        done = subprocess.run(
            [sys.executable, __file__, "--child", str(workers)],
            capture_output=True,
            text=True,
            check=False,
        )
        if done.returncode != 0:
            raise SystemExit(done.stderr[-2000:])
        results[workers] = json.loads(done.stdout.strip().splitlines()[-1])
    print("reduced assembly experiment, 4 runs x 5 generations, population 16, 1040-step worlds:")
    for w, r in results.items():
        per_task = r["task_seconds"] / max(1, r["tasks"])
        print(
            f"  {w} worker{'s' if w > 1 else ''}: {r['wall']:.1f} s, {r['evaluations']} "
            f"evaluations ({r['evaluations'] / r['wall']:.2f}/s), {r['tasks']} tasks of "
            f"{per_task:.2f} s compute on average, recording {r['record_seconds']:.2f} s"
        )
    one, two = results[1], results[2]
    speedup = one["wall"] / two["wall"]
    print(f"  2 workers against 1: {speedup:.2f}x (ideal 2x; efficiency {speedup / 2:.0%})")
    print(
        f"  Ray per task: {two['alone'] * 1e3:.2f} ms alone, {two['in_flight'] * 1e3:.2f} ms "
        "each with 1000 in flight"
    )
    mean_task = two["task_seconds"] / max(1, two["tasks"])
    overhead = two["alone"] / mean_task
    print(
        f"  a task's scheduling is {overhead:.2%} of its compute: at 16 or 400 cores that stays "
        "the same, as tasks stay this size"
    )


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        child(int(sys.argv[2]))
    else:
        main()
