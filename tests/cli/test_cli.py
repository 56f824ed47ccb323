"""The command line through its real entry point: exit codes, messages, what gets written."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from evoplat.store import open_store
from evoplat.store._schema import head_revision

from conftest import ROOT, SMALL_JOB, write_job
from console_script import cli

BASELINE_N3 = {
    "morphology": [1, 2, 3],
    "controller": [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0],
}


@pytest.fixture
def db(tmp_path: Path) -> str:
    return str(tmp_path / "cli.db")


@pytest.fixture
def finished(db: str, small_job: Path) -> str:
    code, _out, err = cli("run", str(small_job), "--db", db, "--inline", "--quiet")
    assert code == 0, err
    return db


def test_help_everywhere() -> None:
    code, out, _ = cli("--help")
    assert code == 0
    for command in (
        "run",
        "submit",
        "work",
        "resume",
        "status",
        "show",
        "export",
        "evaluate",
        "db",
    ):
        assert command in out
        code, text, _ = cli(command, "--help")
        assert code == 0 and "Usage" in text
    assert cli("db", "upgrade", "--help").code == 0
    assert cli("db", "check", "--help").code == 0
    code, out, _ = cli("--version")
    assert code == 0 and out.startswith("evoplat ")


def test_run_records_and_says_where_and_how_to_look(db: str, small_job: Path) -> None:
    code, out, err = cli("run", str(small_job), "--db", db, "--inline", "--quiet")
    assert code == 0, err
    assert 'created experiment "small"' in out
    assert "worked 4 runs to the end" in out
    assert f"results: sqlite:///{db}" in out
    assert "evoplat status --db" in out and "evoplat export small" in out
    code, out, _ = cli("run", str(small_job), "--db", db, "--inline", "--quiet")
    assert code == 0 and "nothing to do: 4 finished" in out


def test_run_overrides_and_name(db: str, small_job: Path) -> None:
    code, _out, err = cli(
        "run",
        str(small_job),
        "--db",
        db,
        "--inline",
        "--quiet",
        "--set",
        "family.segments=2",
        "--set",
        "experiment.replicates=1",
        "--name",
        "two",
    )
    assert code == 0, err
    store = open_store(db)
    runs = store.runs(store.experiment("two").id)
    assert len(runs) == 2 and {r.params["family"]["segments"] for r in runs} == {2}
    store.close()
    code, _, err = cli("run", str(small_job), "--db", db, "--inline", "--quiet", "--name", "two")
    assert code == 2 and "already exists" in err and "--name" in err


BAD_JOBS = [
    ("segments = 3", "segmnets = 3", "family.segmnets: unknown key"),
    ("population = 12", "population = -1", "algorithm.population: expected an integer >= 2"),
    ('name = "arrowbot"', 'name = "arowbot"', 'family.name: unknown family "arowbot"'),
    ("[0.0, 0.2]", "[]", "sweep.family.p_morphology: empty sweep"),
]


@pytest.mark.parametrize("old, new, message", BAD_JOBS)
def test_a_bad_job_is_one_line_and_creates_nothing(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    job = write_job(tmp_path, SMALL_JOB.replace(old, new), "bad.toml")
    db = tmp_path / "never.db"
    code, _out, err = cli("run", str(job), "--db", str(db), "--inline")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], err
    assert str(job) in lines[0]
    assert not db.exists()


def test_malformed_toml_and_missing_file(tmp_path: Path) -> None:
    job = write_job(tmp_path, "[experiment\nname = 1", "broken.toml")
    code, _, err = cli("run", str(job), "--db", str(tmp_path / "x.db"))
    assert code == 2 and "not valid TOML" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("submit", str(tmp_path / "missing.toml"), "--db", str(tmp_path / "x.db"))
    assert code == 2 and "no such file" in err


def test_submit_then_work(db: str, small_job: Path) -> None:
    code, out, _ = cli("submit", str(small_job), "--db", db)
    assert code == 0 and "queued experiment" in out
    code, out, _ = cli("submit", str(small_job), "--db", db)
    assert code == 0 and "submitted before" in out
    code, out, err = cli("status", "--db", db, "--json")
    assert code == 0
    assert {r["status"] for r in json.loads(out)} == {"queued"}
    code, out, err = cli("work", "--db", db, "--inline", "--quiet")
    assert code == 0, err
    assert "worked 4 runs" in out


def test_status_json_fields(finished: str) -> None:
    code, out, _ = cli("status", "--db", finished, "--json")
    runs = json.loads(out)
    assert code == 0 and len(runs) == 4
    for run in runs:
        assert {"run_id", "experiment", "status", "generation"} <= set(run)
        assert run["status"] == "finished" and run["generation"] == 12
        assert run["best_error"] < 0.5
    code, out, _ = cli("status", "--db", finished)
    assert code == 0 and "small" in out and "finished" in out


def test_show(finished: str) -> None:
    code, out, _ = cli("show", "1", "--db", finished, "--json")
    info = json.loads(out)
    assert code == 0
    assert info["params"]["family"]["segments"] == 3
    best = info["best_genome"]
    assert set(best["genome"]) == {"morphology", "controller"}
    assert best["metrics"]["error"] == info["best_error"]
    code, out, _ = cli("show", "1", "--db", finished)
    assert code == 0 and "best genome" in out
    code, _, err = cli("show", "999", "--db", finished)
    assert code == 2 and "no run 999" in err


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export(finished: str, tmp_path: Path, fmt: str) -> None:
    out_dir = tmp_path / "export"
    code, _out, err = cli(
        "export", "small", "--out", str(out_dir), "--db", finished, "--format", fmt
    )
    assert code == 0, err
    read = pd.read_parquet if fmt == "parquet" else pd.read_csv
    files = {
        name: read(out_dir / f"{name}.{fmt}")
        for name in ("runs", "generations", "genomes", "population", "fronts", "lineages")
    }
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(f"{n}.{fmt}" for n in files)
    runs = files["runs"]
    assert len(runs) == 4 and "family.p_morphology" in runs.columns
    assert set(runs["family.p_morphology"]) == {0.0, 0.2}
    gens = files["generations"]
    assert {"run_id", "generation", "best_error", "front_size", "mu_l1", "mu_hamming"} <= set(
        gens.columns
    )
    assert len(gens) == 4 * 13
    genomes = files["genomes"]
    assert {
        "run_id",
        "genome_id",
        "parent_id",
        "birth_generation",
        "operator",
        "error",
        "connections",
        "genome",
    } <= set(genomes.columns)
    assert set(json.loads(genomes["genome"].iloc[0])) == {"morphology", "controller"}
    assert len(files["population"]) == 4 * 13 * 12
    fronts = files["fronts"]
    assert (
        fronts.groupby(["run_id", "generation"]).size()
        == gens.set_index(["run_id", "generation"])["front_size"]
    ).all()
    # Only algorithms that keep lineages (scaffolding-lineages) write any.
    assert len(files["lineages"]) == 0 and "lineage_id" in files["lineages"].columns
    code, _, err = cli("export", "nope", "--out", str(tmp_path / "x"), "--db", finished)
    assert code == 2 and "no experiment" in err


def test_evaluate_reads_json_lines(tmp_path: Path) -> None:
    lines = "\n".join(
        json.dumps(g) for g in [BASELINE_N3, {"morphology": [0, 0, 0], "controller": [0] * 18}]
    )
    code, out, err = cli("evaluate", "arrowbot", "--set", "segments=3", input=lines + "\n")
    assert code == 0, err
    first, second = (json.loads(line) for line in out.strip().splitlines())
    assert f"{first['error']:.10f}" == "-6.9408767850" and first["connections"] == 3
    assert second == {"error": 0.0, "connections": 0.0}
    code, _, err = cli("evaluate", "arrowbot", input="{not json}\n")
    assert code == 2 and "stdin line 1: not JSON" in err
    code, _, err = cli("evaluate", "arrowbot", input=json.dumps({"morphology": [1]}) + "\n")
    assert code == 2 and "stdin line 1" in err
    code, _, err = cli("evaluate", "arrowbot", "--set", "segments=zero", input="")
    assert code == 2 and "segments" in err
    code, _, err = cli("evaluate", "nosuchfamily", input="")
    assert code == 2 and "unknown family" in err


def test_db_upgrade_and_check(tmp_path: Path) -> None:
    db = str(tmp_path / "fresh.db")
    code, _, err = cli("db", "check", "--db", db)
    assert code == 1 and "evoplat db upgrade" in err
    code, out, _ = cli("db", "upgrade", "--db", db)
    assert code == 0 and f"-> {head_revision()}" in out
    code, out, _ = cli("db", "upgrade", "--db", db)
    assert code == 0 and f"already at schema revision {head_revision()}" in out
    code, out, _ = cli("db", "check", "--db", db, "--json")
    assert code == 0 and json.loads(out)["up_to_date"] is True


def test_an_unreachable_database_is_one_line_without_the_password() -> None:
    url = "postgresql+psycopg://someone:s3cret@127.0.0.1:1/nothing"
    for args in (["status", "--db", url], ["db", "check", "--db", url]):
        code, out, err = cli(*args)
        assert code == 1
        assert "s3cret" not in err + out and "***" in err
        assert len(err.strip().splitlines()) == 1


def test_an_unreachable_ray_address_is_one_line_and_writes_nothing(
    db: str, small_job: Path
) -> None:
    code, _, err = cli("run", str(small_job), "--db", db, "--ray-address", "127.0.0.1:1")
    assert code == 1 and "no Ray cluster answers at 127.0.0.1:1" in err
    assert len(err.strip().splitlines()) == 1
    assert not Path(db).exists()
    assert cli("db", "upgrade", "--db", db).code == 0
    code, _, err = cli("run", str(small_job), "--db", db, "--ray-address", "127.0.0.1:1")
    assert code == 1
    store = open_store(db)
    assert store.experiments() == []
    store.close()
    code, _, err = cli("run", str(small_job), "--db", db, "--ray-address", "x:1", "--inline")
    assert code == 2 and "exclude each other" in err


def test_read_only_commands_do_not_create_databases(tmp_path: Path) -> None:
    missing = tmp_path / "missing.db"
    for args in (["status"], ["show", "1"], ["export", "x", "--out", str(tmp_path / "out")]):
        code, _, err = cli(*args, "--db", str(missing))
        assert code == 2 and "no database at" in err, args
    code, _, err = cli("db", "check", "--db", str(missing))
    assert code == 1 and "no database at" in err
    assert not missing.exists() and not (tmp_path / "out").exists()


def test_resume_with_nothing_to_do(finished: str) -> None:
    code, out, _ = cli("resume", "--db", finished)
    assert code == 0 and "nothing to resume" in out


@pytest.mark.slow
@pytest.mark.ray
def test_the_console_script_runs_the_quickstart_on_ray(tmp_path: Path, evoplat_bin: str) -> None:
    env = dict(os.environ)
    proc = subprocess.run(
        [
            evoplat_bin,
            "run",
            str(ROOT / "jobs" / "quickstart.toml"),
            "--set",
            "experiment.generations=10",
            "--set",
            "experiment.replicates=1",
            "--workers",
            "2",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "worked 2 runs to the end" in proc.stdout
    assert (tmp_path / "evoplat.db").exists()
    status = subprocess.run(
        [evoplat_bin, "status", "--json"], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert {r["status"] for r in json.loads(status.stdout)} == {"finished"}
