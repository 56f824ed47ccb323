"""Rows written per second while recording a run, on SQLite and on Postgres.

Records the generations of a real N = 3 run (computed first, in memory) through
``Store.record_generation`` - one transaction per generation, as the driver does - and divides
the rows written (genomes + population + generation + checkpoint) by the time taken.

Run: .venv/bin/python benchmarks/store_rows.py [--postgres URL]
"""

from __future__ import annotations

import argparse
import os
import secrets
import tempfile
import time
from pathlib import Path

from evoplat.driver import submit
from evoplat.execution import RunProgram, RunState
from evoplat.families import evaluate
from evoplat.jobs import parse_job
from evoplat.store import open_store

JOB = """
[experiment]
name = "rows"
generations = {generations}
[family]
name = "arrowbot"
[algorithm]
name = "stochastic-pareto"
population = 50
"""


def records(generations: int) -> list:
    spec = parse_job(JOB.format(generations=generations), "rows.toml")
    from evoplat.jobs import expand
    from evoplat.records import RunSetup

    run = expand(spec)[0]
    setup = RunSetup(
        1,
        "arrowbot",
        {k: v for k, v in run.params["family"].items() if k != "name"},
        "stochastic-pareto",
        {k: v for k, v in run.params["algorithm"].items() if k != "name"},
        run.seed,
        "default",
        generations,
    )
    program = RunProgram.build(RunState(setup, None))
    out = []
    while not program.finished:
        genomes = program.ask()
        out.append(program.tell(evaluate(program.family, genomes, program.family_params)))
    return out


def measure(url: str, recs: list, generations: int) -> tuple[float, int]:
    store = open_store(url)
    _exp, _ = submit(store, parse_job(JOB.format(generations=generations), "rows.toml"))
    (run,) = store.claim_runs("bench", limit=1, lease_seconds=600)
    rows = 0
    start = time.perf_counter()
    for r in recs:
        rec = type(r)(
            run.id,
            r.generation,
            r.genome_rows,
            r.population,
            r.front,
            r.best_genome_id,
            r.summary,
            r.checkpoint,
        )
        store.record_generation("bench", rec, 600)
        rows += len(r.genome_rows) + 2
    seconds = time.perf_counter() - start
    store.close()
    return seconds, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=600)
    parser.add_argument(
        "--postgres",
        default=os.environ.get(
            "EVOPLAT_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
        ),
    )
    args = parser.parse_args()
    recs = records(args.generations)
    with tempfile.TemporaryDirectory() as tmp:
        seconds, rows = measure(f"sqlite:///{Path(tmp) / 'rows.db'}", recs, args.generations)
    members = sum(len(r.population) for r in recs)
    print(
        f"per generation: one transaction with ~{rows / len(recs) - 2:.0f} genome rows, the "
        f"generation row (population and front as JSON arrays, {members / len(recs):.0f} "
        "members), the checkpoint"
    )
    print(
        f"SQLite:   {rows:,} rows in {len(recs)} transactions, {seconds:.2f} s: "
        f"{rows / seconds:,.0f} rows/s, {seconds / len(recs) * 1000:.2f} ms per generation"
    )
    import sqlalchemy as sa

    schema = f"bench_{secrets.token_hex(4)}"
    engine = sa.create_engine(args.postgres)
    try:
        with engine.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    except sa.exc.OperationalError as exc:
        print(f"Postgres: not reachable ({str(exc.orig).splitlines()[0]})")
        return
    try:
        sep = "&" if "?" in args.postgres else "?"
        url = f"{args.postgres}{sep}options=-csearch_path%3D{schema}"
        seconds, rows = measure(url, recs, args.generations)
        print(
            f"Postgres: {rows:,} rows in {len(recs)} transactions, {seconds:.2f} s: "
            f"{rows / seconds:,.0f} rows/s, {seconds / len(recs) * 1000:.2f} ms per generation"
        )
    finally:
        with engine.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        engine.dispose()


if __name__ == "__main__":
    main()
