"""The platform against the fastest simple thing a user could write instead.

Both run the same sweep - 10 runs of 600 generations, N = 3, population 50 - with the same
family and algorithm code:

* baseline: ``multiprocessing.Pool`` with one process per core, each run a plain ask/tell loop,
  nothing recorded;
* platform: ``evoplat`` with a local Ray and a SQLite file, every genome, population, front,
  summary and checkpoint recorded (what ``evoplat run`` does), including Ray's start-up.

Prints the ratio and where the time goes. Run: .venv/bin/python benchmarks/platform_overhead.py
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from evoplat.algorithms import StochasticPareto
from evoplat.driver import Driver, submit
from evoplat.execution import ray_executor
from evoplat.families import evaluate, load_family
from evoplat.jobs import expand, parse_job
from evoplat.store import open_store

JOB = """
[experiment]
name = "overhead"
seed = 11
replicates = {runs}
generations = {generations}

[family]
name = "arrowbot"
segments = 3
p_morphology = 0.2

[algorithm]
name = "stochastic-pareto"
population = 50
p_cc = 1.0
"""


def bare_run(args: tuple[int, int]) -> tuple[float, float, float]:
    """One run, nothing recorded; returns (best error, evaluation s, ask/tell s)."""
    seed, generations = args
    family = load_family("arrowbot")
    fparams = family.resolve({"segments": 3, "p_morphology": 0.2})
    aparams = StochasticPareto.resolve({"population": 50, "p_cc": 1.0}, family)
    algo = StochasticPareto.create(family, fparams, aparams, seed=seed, rng="default")
    t_eval = t_algo = 0.0
    best = float("inf")
    for _ in range(generations + 1):
        t0 = time.perf_counter()
        asked = algo.ask()
        t1 = time.perf_counter()
        metrics = evaluate(family, [i.genome for i in asked], fparams)
        t2 = time.perf_counter()
        out = algo.tell(metrics)
        t3 = time.perf_counter()
        t_eval += t2 - t1
        t_algo += (t1 - t0) + (t3 - t2)
        best = out.summary["best_error"]
    return best, t_eval, t_algo


def baseline(seeds: list[int], generations: int) -> tuple[float, float, float]:
    start = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(os.cpu_count()) as pool:
        results = pool.map(bare_run, [(s, generations) for s in seeds])
    wall = time.perf_counter() - start
    return wall, sum(r[1] for r in results), sum(r[2] for r in results)


def platform(job: str, db: Path, overrides: list[str]) -> tuple[float, float, Any, int, int]:
    start = time.perf_counter()
    store = open_store(str(db))
    exp, _ = submit(store, parse_job(job, "overhead.toml", overrides))
    executor = ray_executor()
    ray_ready = time.perf_counter()
    summary = Driver(store, executor).work(experiment_id=exp.id)
    executor.close()
    wall = time.perf_counter() - start
    store.close()
    engine = sa.create_engine(f"sqlite:///{db}")
    with engine.connect() as conn:
        ((rows, members),) = conn.execute(
            sa.text(
                "SELECT (SELECT count(*) FROM genomes) + 2 * (SELECT count(*) FROM generations), "
                "(SELECT count(*) FROM population)"
            )
        ).all()
    engine.dispose()
    return wall, ray_ready - start, summary, int(rows), int(members)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--generations", type=int, default=600)
    args = parser.parse_args()
    job = JOB.format(runs=args.runs, generations=args.generations)
    seeds = [r.seed for r in expand(parse_job(job, "overhead.toml"))]
    cores = os.cpu_count()
    print(
        f"sweep: {args.runs} runs x {args.generations} generations, N = 3, population 50, "
        f"{cores} cores"
    )
    b_wall, b_eval, b_algo = baseline(seeds, args.generations)
    print(f"baseline (multiprocessing.Pool({cores}), nothing recorded): {b_wall:.2f} s")
    print(
        f"  summed over processes: evaluation {b_eval:.2f} s, mutation + selection {b_algo:.2f} s"
    )
    for label, overrides in (
        ("platform (local Ray, SQLite, everything recorded)", []),
        (
            "platform without the evaluation memo ([execution] cache = false)",
            ["execution.cache=false"],
        ),
    ):
        with tempfile.TemporaryDirectory() as tmp:
            p_wall, ray_start, summary, rows, members = platform(
                job, Path(tmp) / "bench.db", overrides
            )
        print(f"{label}: {p_wall:.2f} s (of which Ray start-up {ray_start:.2f} s)")
        print(
            f"  worker compute (evaluation + mutation + selection) {summary.task_seconds:.2f} s "
            f"in {summary.tasks} tasks, {summary.evaluations:,} of {summary.genomes:,} genomes "
            f"simulated; recording {summary.record_seconds:.2f} s ({rows:,} rows and "
            f"{members:,} population memberships, "
            f"{rows / max(summary.record_seconds, 1e-9):,.0f} rows/s)"
        )
        other = p_wall - ray_start - summary.record_seconds
        print(f"  driver time not spent recording (scheduling, waiting for workers): {other:.2f} s")
        print(
            f"  ratio platform / baseline: {p_wall / b_wall:.2f}x "
            f"(without Ray start-up: {(p_wall - ray_start) / b_wall:.2f}x); target <= 1.5x"
        )


if __name__ == "__main__":
    main()
