"""``evoplat status``: one row per grid point by default, one per run with ``--runs``, and
``--json`` one object per run either way."""

from __future__ import annotations

import json
import math
import socket
import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest

from evoplat.errors import EvoplatError
from evoplat.store import open_store

from conftest import SMALL_JOB, postgres_base_url, write_job
from console_script import HEAVY, assert_one_error_line, cli, modules_after, run_all
from sample_jobs import tiny_job

UNSWEPT_JOB = tiny_job("unswept", replicates=3)

GRN_JOB = """
[experiment]
name = "tiny-grn"
seed = 4
replicates = 3
generations = 3

[family]
name = "grn"
size = 10

[algorithm]
name = "stochastic-pareto"
population = 10
"""

RUN_KEYS = {
    "run_id",
    "experiment",
    "experiment_id",
    "status",
    "generation",
    "generations",
    "point",
    "replicate",
    "seed",
    "objective",
    "held_by",
    "error",
}

ELSEWHERE = "elsewhere:1:1.00:a"  # a driver on another host: its run stays "running"


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Four experiments: ``small`` (2 grid points x 2 replicates, finished), ``unswept``
    (3 replicates, finished), ``tiny-grn`` (3 replicates of a maximised objective, finished)
    and ``later`` (``small`` again: one run held by a driver elsewhere, the others finished)."""
    folder = tmp_path_factory.mktemp("status")
    db = str(folder / "status.db")
    for body, name in ((SMALL_JOB, "small.toml"), (UNSWEPT_JOB, "u.toml"), (GRN_JOB, "g.toml")):
        code, _, err = cli("run", str(write_job(folder, body, name)), "--db", db, "--inline", "-q")
        assert code == 0, err
    small = str(folder / "small.toml")
    code, _, err = cli("submit", small, "--db", db, "--name", "later")
    assert code == 0, err
    store = open_store(db)
    try:
        later = store.experiment("later")
        held = store.claim_runs(ELSEWHERE, limit=1, lease_seconds=3600, experiment_id=later.id)
        assert len(held) == 1
    finally:
        store.close()
    code, _, err = cli("work", "--db", db, "--inline", "-q", "--experiment", "later")
    assert code == 0, err
    return db


def status(db: str, *args: str) -> str:
    """``evoplat status`` through the console script, wide enough that no cell wraps."""
    (outcome,) = run_all([["status", "--db", db, *args]], Path(db).parent, env={"COLUMNS": "200"})
    assert outcome.code == 0, outcome.stderr
    return outcome.stdout


def tables(text: str) -> dict[str, tuple[list[str], list[list[str]], str]]:
    """Each experiment's table in ``status`` output: its header, its rows (cells) and the
    summary line below it, by experiment name."""
    found: dict[str, tuple[list[str], list[list[str]], str]] = {}
    name = ""
    header: list[str] = []
    rows: list[list[str]] = []
    for line in text.splitlines():
        if "(experiment " in line and not line.startswith(" "):
            name, header, rows = line.split(" (experiment ")[0], [], []
        elif line.startswith("┃"):
            header = [c.strip() for c in line.strip("┃").split("┃")]
        elif line.startswith("│"):
            rows.append([c.strip() for c in line.strip("│").split("│")])
        elif line.startswith("  ") and name:
            found[name] = (header, rows, line.strip())
    return found


def per_run(db: str) -> list[dict[str, Any]]:
    code, out, err = cli("status", "--db", db, "--json")
    assert code == 0, err
    runs: list[dict[str, Any]] = json.loads(out)
    return runs


def expected_row(runs: list[dict[str, Any]], goal: str) -> tuple[str, str, str]:
    """The progress, best and mean cells of one grid point's row, from its runs' JSON."""
    metric = runs[0]["objective"]
    done = sum(0 if r["generation"] is None else r["generation"] + 1 for r in runs)
    total = sum(r["generations"] + 1 for r in runs)
    values = [r[f"best_{metric}"] for r in runs if r[f"best_{metric}"] is not None]
    pick = min if goal == "min" else max
    best = f"{metric} {pick(values):.10g}" if values else "-"
    mean = f"{math.fsum(values) / len(values):.6g}" if values else "-"
    if values and len(values) < len(runs):
        mean += f" ({len(values)} of {len(runs)} runs)"
    return f"{done}/{total} ({100 * done // total}%)", best, mean


def test_one_row_per_grid_point(db: str) -> None:
    runs = per_run(db)
    found = tables(status(db))
    assert list(found) == ["small", "unswept", "tiny-grn", "later"]
    header, rows, summary = found["small"]
    assert header == ["point", "runs", "progress", "best", "mean"]
    assert [row[:2] for row in rows] == [
        ["p_morphology=0.0", "2 finished"],
        ["p_morphology=0.2", "2 finished"],
    ]
    for row, p in zip(rows, (0.0, 0.2), strict=True):
        point = [
            r
            for r in runs
            if r["experiment"] == "small" and r["point"] == {"family.p_morphology": p}
        ]
        assert len(point) == 2
        assert tuple(row[2:]) == expected_row(point, "min")
        assert row[2] == "26/26 (100%)"  # generations 0..12 of two runs
    assert summary.startswith("4 finished  (sqlite:///")


def test_a_maximised_objective_is_best_at_its_largest(db: str) -> None:
    runs = [r for r in per_run(db) if r["experiment"] == "tiny-grn"]
    _header, rows, _summary = tables(status(db))["tiny-grn"]
    assert len({r["best_fitness"] for r in runs}) > 1  # so that max and min differ
    assert len(rows) == 1 and rows[0][:2] == ["-", "3 finished"]
    assert tuple(rows[0][2:]) == expected_row(runs, "max")
    assert rows[0][3] == f"fitness {max(r['best_fitness'] for r in runs):.10g}"


def test_an_experiment_without_a_sweep_is_one_row(db: str) -> None:
    runs = [r for r in per_run(db) if r["experiment"] == "unswept"]
    _header, rows, summary = tables(status(db, "--experiment", "unswept"))["unswept"]
    assert rows == [["-", "3 finished", "9/9 (100%)", *expected_row(runs, "min")[1:]]]
    assert summary.startswith("3 finished  (")


def test_a_point_with_runs_in_several_states(db: str) -> None:
    runs = [r for r in per_run(db) if r["experiment"] == "later"]
    (held,) = [r for r in runs if r["status"] == "running"]
    assert held["held_by"] == ELSEWHERE and held["generation"] is None
    _header, rows, summary = tables(status(db, "--experiment", "later"))["later"]
    mixed = [row for row in rows if row[1] == "1 finished, 1 running"]
    assert len(mixed) == 1 and len(rows) == 2
    point = [r for r in runs if r["point"] == held["point"]]
    progress, best, mean = expected_row(point, "min")
    assert progress == "13/26 (50%)" and mean.endswith(" (1 of 2 runs)")
    assert mixed[0][2:] == [progress, best, mean]
    assert summary.startswith("3 finished, 1 running  (")


def test_runs_gives_one_row_per_run(db: str) -> None:
    runs = per_run(db)
    found = tables(status(db, "--runs"))
    header, rows, summary = found["small"]
    assert header == ["run", "point", "rep", "status", "generation", "best"]
    small = [r for r in runs if r["experiment"] == "small"]
    assert [row[0] for row in rows] == [str(r["run_id"]) for r in small]
    for row, run in zip(rows, small, strict=True):
        assert row[2:5] == [str(run["replicate"]), "finished", "12/12"]
        assert row[5] == f"error {run['best_error']:.10g}"
    assert summary.startswith("4 finished  (")
    (running,) = [row for row in found["later"][1] if row[3] == "running"]
    assert running[4:] == ["-/12", "-"]


def test_json_is_one_object_per_run_with_or_without_runs(db: str) -> None:
    runs = per_run(db)
    code, out, err = cli("status", "--db", db, "--json", "--runs")
    assert code == 0, err
    assert json.loads(out) == runs
    assert len(runs) == 4 + 3 + 3 + 4
    for run in runs:
        assert set(run) == RUN_KEYS | {f"best_{run['objective']}"}
    code, out, err = cli("status", "--db", db, "--json", "--experiment", "unswept")
    assert code == 0, err
    assert [r["run_id"] for r in json.loads(out)] == [
        r["run_id"] for r in runs if r["experiment"] == "unswept"
    ]


# -- the listing reader: no SQLAlchemy, and the SQL store's refusals word for word -------------


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A small database whose runs are all finished (no lease to judge)."""
    folder = tmp_path_factory.mktemp("finished")
    db = str(folder / "finished.db")
    code, _, err = cli("run", str(write_job(folder, tiny_job())), "--db", db, "--inline", "-q")
    assert code == 0, err
    return db


@pytest.mark.parametrize("args", [[], ["--runs"], ["--json"], ["--experiment", "tiny"]])
def test_status_reads_without_sqlalchemy(finished: str, args: list[str]) -> None:
    """`evoplat status` reads with the database's driver alone: SQLAlchemy, Alembic and psycopg
    are not imported for a SQLite file (benchmarks/cli_startup.py times it)."""
    imported = modules_after(["status", "--db", finished, *args], Path(finished).parent)
    assert not imported & {"sqlalchemy", "alembic", "psycopg", *HEAVY}


def test_status_of_held_runs_reads_without_sqlalchemy(db: str) -> None:
    """Judging whether a lease holder is gone does not bring the SQL store in either."""
    imported = modules_after(["status", "--db", db, "--experiment", "later"], Path(db).parent)
    assert not imported & {"sqlalchemy", "alembic", "psycopg", *HEAVY}


def test_status_on_postgres_reads_without_sqlalchemy(postgres_url: str, tmp_path: Path) -> None:
    code, _, err = cli(
        "run", str(write_job(tmp_path, tiny_job())), "--db", postgres_url, "--inline", "-q"
    )
    assert code == 0, err
    imported = modules_after(["status", "--db", postgres_url], tmp_path)
    assert "psycopg" in imported
    assert not imported & {"sqlalchemy", "alembic", *HEAVY}
    (outcome,) = run_all([["status", "--db", postgres_url, "--json"]], tmp_path)
    assert outcome.code == 0, outcome.stderr
    assert [r["status"] for r in json.loads(outcome.stdout)] == ["finished", "finished"]


def store_refusal(db: str, experiment: str | None = None) -> EvoplatError:
    """What the SQL store (what `evoplat status` read with before the listing reader) says."""
    with pytest.raises(EvoplatError) as info:
        store = open_store(db, read_only=True)
        try:
            with store.snapshot() as reader:
                for e in [reader.experiment(experiment)] if experiment else reader.experiments():
                    reader.runs(e.id)
        finally:
            store.close()
    return info.value


def broken_databases(folder: Path, finished: str) -> dict[str, list[str]]:
    """``status`` arguments that each meet one refusal."""
    (folder / "dir.db").mkdir(exist_ok=True)
    (folder / "garbage.db").write_bytes(b"not a SQLite database\n" * 100)
    for name, revision in (("old.db", "0002"), ("future.db", "9999")):
        with closing(sqlite3.connect(folder / name)) as conn:
            conn.execute("CREATE TABLE IF NOT EXISTS alembic_version (version_num TEXT)")
            conn.execute("DELETE FROM alembic_version")
            conn.execute("INSERT INTO alembic_version VALUES (?)", (revision,))
            conn.commit()
    with closing(sqlite3.connect(folder / "other.db")) as conn:
        conn.execute("CREATE TABLE IF NOT EXISTS foo (x INTEGER)")
    (folder / "empty.db").touch()
    return {
        "no file": ["--db", str(folder / "missing.db")],
        "a directory": ["--db", str(folder / "dir.db")],
        "not a database": ["--db", str(folder / "garbage.db")],
        "no schema": ["--db", str(folder / "empty.db")],
        "not evoplat's": ["--db", str(folder / "other.db")],
        "an older revision": ["--db", str(folder / "old.db")],
        "a newer revision": ["--db", str(folder / "future.db")],
        "an unknown experiment": ["--db", finished, "--experiment", "nope"],
        "a malformed URL": ["--db", "postgresql+psycopg://u:s3cret@h:abc/db"],
    }


def test_status_refuses_as_the_sql_store_does(finished: str, tmp_path: Path) -> None:
    """Each refusal is the SQL store's one line, word for word, with its exit status."""
    cases = broken_databases(tmp_path, finished)
    outcomes = run_all([["status", *args] for args in cases.values()], tmp_path)
    for (case, args), outcome in zip(cases.items(), outcomes, strict=True):
        experiment = args[3] if len(args) > 2 else None
        want = store_refusal(args[1], experiment)
        line = assert_one_error_line(outcome, want.exit_code)
        assert line == f"error: {want}", case


def test_status_on_an_unreachable_postgres_refuses_as_the_sql_store_does(tmp_path: Path) -> None:
    base = postgres_base_url()
    if base is None:
        pytest.skip("EVOPLAT_TEST_POSTGRES_URL is not set")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"postgresql://evo:s3cret@127.0.0.1:{port}/test"
    (outcome,) = run_all([["status", "--db", url]], tmp_path)
    want = store_refusal(url)
    line = assert_one_error_line(outcome, want.exit_code, "evo:***@127.0.0.1")
    assert line == f"error: {want}" and "s3cret" not in line
