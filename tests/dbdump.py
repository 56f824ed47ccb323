"""Dump a run database's results in a backend- and id-independent form, for equality tests."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import filelock
import sqlalchemy as sa

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import JobSpec, load_job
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


_references: Path | None = None
"""Where :func:`undisturbed` keeps the reference runs of this test run (set by conftest's
session fixture: one folder for all pytest-xdist processes of the run), or ``None``: every call
runs its job again."""


def keep_references_in(folder: Path | None) -> None:
    """Make :func:`undisturbed` run each job once in ``folder`` and copy that database for
    every later call, from any process that uses the same folder (``None``: no reuse)."""
    global _references
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    _references = folder


def reference_key(job: JobSpec) -> str:
    """What determines an undisturbed run's results, as a file name: the job after overrides,
    and the EVOPLAT_ variables of the environment (the stand-in families read some). The code,
    which decides them too, does not change within a test run, and references live no longer
    than one."""
    env = {k: v for k, v in os.environ.items() if k.startswith("EVOPLAT_")}
    text = json.dumps({"job": job.document, "env": env}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _run_inline(path: Path, job: JobSpec) -> None:
    """Run ``job`` to its end inline into a new SQLite database at ``path``."""
    store = open_store(f"sqlite:///{path}")
    try:
        exp, _ = submit(store, job)
        Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    finally:
        store.close()


def _copy_database(source: Path, target: Path) -> None:
    """A consistent copy of the SQLite database ``source`` (with what its -wal holds)."""
    with (
        contextlib.closing(sqlite3.connect(source)) as src,
        contextlib.closing(sqlite3.connect(target)) as dst,
    ):
        src.backup(dst)


def _remove_database(path: Path) -> None:
    """Remove the SQLite database at ``path`` with its -wal and -shm, if there are any."""
    for file in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
        file.unlink(missing_ok=True)


def undisturbed(
    folder: Path, job: Path, name: str = "reference.db", overrides: Sequence[str] = ()
) -> str:
    """The URL of a SQLite database in ``folder`` holding ``job`` (with ``--set`` style
    ``overrides``) run inline, undisturbed: the results that a disturbed run of it must equal.

    A job is run once per test run (see :func:`keep_references_in`): the first call runs it,
    holding a file lock so that another process asking for the same job meanwhile waits for it
    instead of running it too, and each call gets its own copy (a test may write to its
    database).
    """
    spec = load_job(job, overrides)
    target = folder / name
    if _references is None:
        _run_inline(target, spec)
        return f"sqlite:///{target}"
    key = reference_key(spec)
    done = _references / f"{key}.db"
    with filelock.FileLock(_references / f"{key}.lock"):
        if not done.exists():
            # Run under other names, renamed when whole: a process killed half-way leaves
            # no database that looks done (and the next one clears what it left).
            partial, copy = _references / f"{key}.partial.db", _references / f"{key}.copy.db"
            _remove_database(partial)
            _remove_database(copy)
            _run_inline(partial, spec)
            _copy_database(partial, copy)
            copy.rename(done)
            _remove_database(partial)
    _copy_database(done, target)
    return f"sqlite:///{target}"


def query(url: str, sql: str) -> list[tuple[Any, ...]]:
    """The rows of one read-only SQL statement on the database at ``url`` (tests only: evoplat
    itself never runs SQL text it is given)."""
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return [tuple(row) for row in conn.execute(sa.text(sql))]
    finally:
        engine.dispose()


def execute(url: str, *statements: str) -> None:
    """Run SQL ``statements`` in one transaction on the database at ``url`` (tests only: to
    make the rows or the damage a test needs)."""
    engine = sa.create_engine(url)
    try:
        with engine.begin() as conn:
            for statement in statements:
                conn.execute(sa.text(statement))
    finally:
        engine.dispose()
