"""Dump a run database's results in a backend- and id-independent form, for equality tests."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store


def dump(url: str, experiment: str | None = None) -> dict[tuple[Any, ...], dict[str, Any]]:
    """Everything recorded per run, keyed by (experiment name, grid point, replicate).

    Run ids and wall-clock times are left out: they differ between databases that hold the
    same results.
    """
    store = open_store(url, initialize=False)
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    try:
        with store.snapshot() as reader:
            exps = [reader.experiment(experiment)] if experiment else reader.experiments()
            for exp in exps:
                for run in reader.runs(exp.id):
                    key = (exp.name, run.point_index, run.replicate)
                    cp = reader.checkpoint(run.id)
                    out[key] = {
                        "seed": run.seed,
                        "status": run.status,
                        "generation": run.generation,
                        "params": run.params,
                        "genomes": [row[1:] for row in reader.rows("genomes", [run.id])],
                        "population": [row[1:] for row in reader.rows("population", [run.id])],
                        "generations": [row[1:] for row in reader.rows("generations", [run.id])],
                        "lineages": [row[1:] for row in reader.rows("lineages", [run.id])],
                        "checkpoint": None if cp is None else (cp.generation, cp.state),
                    }
    finally:
        store.close()
    return out


def assert_same_results(a: str, b: str, experiment: str | None = None) -> None:
    """Two databases hold identical results, genome for genome and metric for metric."""
    da, db = dump(a, experiment), dump(b, experiment)
    assert da.keys() == db.keys()
    for key in da:
        for part in (
            "seed",
            "status",
            "generation",
            "params",
            "generations",
            "population",
            "genomes",
            "lineages",
            "checkpoint",
        ):
            assert da[key][part] == db[key][part], f"{key}: {part} differs"


def recorded(db: Path) -> int:
    """Generations recorded so far (read while the run writes: SQLite file, read-only)."""
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.1) as conn:
            return int(conn.execute("SELECT count(*) FROM generations").fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def undisturbed(folder: Path, job: Path, name: str = "reference.db") -> str:
    """The URL of a SQLite database in ``folder`` holding ``job`` run inline, undisturbed: the
    results that a disturbed run of it must equal."""
    url = f"sqlite:///{folder / name}"
    store = open_store(url)
    try:
        exp, _ = submit(store, load_job(job))
        Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    finally:
        store.close()
    return url


def query(url: str, sql: str) -> list[tuple[Any, ...]]:
    """The rows of one read-only SQL statement on the database at ``url`` (tests only: evoplat
    itself never runs SQL text it is given)."""
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return [tuple(row) for row in conn.execute(sa.text(sql))]
    finally:
        engine.dispose()
