"""Rows written per second while recording a run, on SQLite and on Postgres.

Records the generations of a real N = 3 run (computed first, in memory) through
``Store.record_generation`` - one transaction per generation, as the driver does - and divides
the rows written (genomes + population + generation + checkpoint) by the time taken.

The floor: the very rows evoplat wrote, read back, then written by the bare database driver
into unindexed tables of the same columns (no keys, no constraints, no lease check, no JSON
made): with ``executemany`` (SQLite) or ``COPY`` (Postgres), once in one transaction per
generation as evoplat does, and once in a single transaction for the whole run - the most any
recording of these rows could reach. The last line is evoplat's rate over that floor:
``recording vs raw: SQLite 0.NN, Postgres 0.NN``.

Run: .venv/bin/python benchmarks/store_rows.py [--postgres URL]
"""

from __future__ import annotations

import argparse
import os
import secrets
import tempfile
import time
from pathlib import Path
from typing import Any

from evoplat.driver import submit
from evoplat.execution import RunProgram, RunState
from evoplat.families import evaluate
from evoplat.jobs import parse_job
from evoplat.store import open_store
from evoplat.store._models import checkpoints, generations, genomes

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


TABLES = ("genomes", "generations", "checkpoints")
"""The tables a generation's write puts rows in (besides moving the run's lease)."""

COLUMNS = {table.name: list(table.columns) for table in (genomes, generations, checkpoints)}
"""Their columns, in the order the floor's tables have them."""


def written(url: str) -> dict[str, list[tuple[Any, ...]]]:
    """The rows of TABLES in the database at ``url``, grouped by generation as they were
    written: every table's rows for generation 0, then for generation 1, ..."""
    import sqlalchemy as sa

    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return {
                table: [tuple(row) for row in conn.execute(sa.select(*COLUMNS[table]))]
                for table in TABLES
            }
    finally:
        engine.dispose()


def by_generation(rows: dict[str, list[tuple[Any, ...]]]) -> list[dict[str, list[tuple[Any, ...]]]]:
    """``rows`` cut into one group a generation: the genomes born in it (column 5,
    ``birth_generation``), its generation row, and one checkpoint row (evoplat rewrites the
    run's one checkpoint every generation: the floor writes it each time too)."""
    count = len(rows["generations"])
    groups: list[dict[str, list[tuple[Any, ...]]]] = [
        {table: [] for table in TABLES} for _ in range(count)
    ]
    born = [c.name for c in COLUMNS["genomes"]].index("birth_generation")
    number = [c.name for c in COLUMNS["generations"]].index("generation")
    for row in rows["genomes"]:
        groups[row[born]]["genomes"].append(row)
    for row in rows["generations"]:
        groups[row[number]]["generations"].append(row)
    for group in groups:
        group["checkpoints"] = rows["checkpoints"]
    return groups


def raw_sqlite(path: Path, rows: dict[str, list[tuple[Any, ...]]]) -> tuple[float, float]:
    """Seconds for the bare ``sqlite3`` module to write ``rows`` into unindexed tables of the
    same columns (WAL, synchronous = NORMAL, as evoplat's store): one transaction per
    generation, and one for all."""
    import sqlite3

    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")
    columns = {table: len(rows[table][0]) for table in TABLES}

    def fresh() -> None:
        for table in TABLES:
            conn.execute(f"DROP TABLE IF EXISTS raw_{table}")
            conn.execute(
                f"CREATE TABLE raw_{table} ({', '.join(f'c{i}' for i in range(columns[table]))})"
            )

    def insert(group: dict[str, list[tuple[Any, ...]]]) -> None:
        for table in TABLES:
            marks = ", ".join("?" * columns[table])
            conn.executemany(f"INSERT INTO raw_{table} VALUES ({marks})", group[table])

    times = []
    for groups in (by_generation(rows), [rows]):
        fresh()
        start = time.perf_counter()
        for group in groups:
            conn.execute("BEGIN")
            insert(group)
            conn.execute("COMMIT")
        times.append(time.perf_counter() - start)
    conn.close()
    return times[0], times[1]


def raw_postgres(url: str, rows: dict[str, list[tuple[Any, ...]]]) -> tuple[float, float]:
    """Seconds for bare psycopg to ``COPY`` ``rows`` into unindexed tables of the same columns
    (``CREATE TABLE ... AS SELECT ... LIMIT 0``: no keys, no indexes): one transaction per
    generation, and one for all."""
    import psycopg
    from sqlalchemy.engine import make_url

    plain = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    with psycopg.connect(plain) as conn:

        def fresh() -> None:
            with conn.transaction():
                for table in TABLES:
                    conn.execute(f"DROP TABLE IF EXISTS raw_{table}")
                    names = ", ".join(c.name for c in COLUMNS[table])
                    conn.execute(f"CREATE TABLE raw_{table} AS SELECT {names} FROM {table} LIMIT 0")

        def insert(group: dict[str, list[tuple[Any, ...]]]) -> None:
            with conn.cursor() as cur:
                for table in TABLES:
                    with cur.copy(f"COPY raw_{table} FROM STDIN") as copy:
                        for row in group[table]:
                            copy.write_row(row)

        times = []
        for groups in (by_generation(rows), [rows]):
            fresh()
            start = time.perf_counter()
            for group in groups:
                with conn.transaction():
                    insert(group)
            times.append(time.perf_counter() - start)
    return times[0], times[1]


def counted(rows: dict[str, list[tuple[Any, ...]]], generations: int) -> int:
    """Rows the floor writes: as :func:`measure` counts them (a checkpoint a generation)."""
    return len(rows["genomes"]) + 2 * generations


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
        same = written(f"sqlite:///{Path(tmp) / 'rows.db'}")
        each, once = raw_sqlite(Path(tmp) / "raw.db", same)
    floor = counted(same, len(recs))
    ratios = {"SQLite": rows / seconds / (floor / once)}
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
    print(
        f"  raw sqlite3 executemany, unindexed: {floor / each:,.0f} rows/s in {len(recs)} "
        f"transactions, {floor / once:,.0f} rows/s in one"
    )
    import sqlalchemy as sa

    schema = f"bench_{secrets.token_hex(4)}"
    engine = sa.create_engine(args.postgres)
    try:
        with engine.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    except sa.exc.OperationalError as exc:
        print(f"Postgres: not reachable ({str(exc.orig).splitlines()[0]})")
        print(f"recording vs raw: SQLite {ratios['SQLite']:.2f}")
        return
    try:
        sep = "&" if "?" in args.postgres else "?"
        url = f"{args.postgres}{sep}options=-csearch_path%3D{schema}"
        seconds, rows = measure(url, recs, args.generations)
        print(
            f"Postgres: {rows:,} rows in {len(recs)} transactions, {seconds:.2f} s: "
            f"{rows / seconds:,.0f} rows/s, {seconds / len(recs) * 1000:.2f} ms per generation"
        )
        same = written(url)
        each, once = raw_postgres(url, same)
        floor = counted(same, len(recs))
        print(
            f"  raw psycopg COPY, unindexed: {floor / each:,.0f} rows/s in {len(recs)} "
            f"transactions, {floor / once:,.0f} rows/s in one"
        )
        ratios["Postgres"] = rows / seconds / (floor / once)
    finally:
        with engine.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        engine.dispose()
    print("recording vs raw: " + ", ".join(f"{name} {ratio:.2f}" for name, ratio in ratios.items()))


if __name__ == "__main__":
    main()
