"""The CLI as a new user meets it: a fast start, resume that finishes what was started, quiet
third-party libraries, one style of help and errors, and URLs as other tools write them."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

from evoplat.cli import app
from evoplat.store import open_store, resolve_url

from console_script import HEAVY, assert_one_error_line, cli, evoplat_exe, modules_after, run_all
from sample_jobs import tiny_job


def test_help_imports_no_library_it_does_not_need(tmp_path: Path) -> None:
    """``evoplat --help`` starts in a fraction of a second: none of the store, the driver,
    the analysis or the families is imported (benchmarks/cli_startup.py times it)."""
    for args in (["--help"], ["run", "--help"], ["export", "-h"]):
        imported = modules_after(args, tmp_path)
        assert not imported & {*HEAVY, "numpy", "sqlalchemy"}, args


def test_status_imports_no_library_it_does_not_need(tmp_path: Path) -> None:
    """``evoplat status`` reads with the database driver alone (evoplat.store.read_listing)."""
    db = tmp_path / "e.db"
    job = tmp_path / "tiny.toml"
    job.write_text(tiny_job())
    assert cli("run", str(job), "--db", str(db), "--inline", "-q").code == 0
    imported = modules_after(["status", "--db", str(db)], tmp_path)
    assert not imported & {*HEAVY, "sqlalchemy"}


@pytest.fixture
def job(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_job())
    return path


def test_resume_continues_queued_runs(tmp_path: Path, job: Path) -> None:
    """``submit`` then a ``work`` killed before it claimed anything leaves the runs queued:
    ``resume`` works them to the end."""
    db = str(tmp_path / "r.db")
    assert cli("submit", str(job), "--db", db).code == 0
    code, out, err = cli("resume", "--db", db, "--inline", "-q")
    assert code == 0, err
    assert "worked 2 runs to the end" in out
    code, out, _ = cli("resume", "--db", db, "--inline")
    assert code == 0 and "nothing to resume: 2 runs, all finished" in out


def test_work_leaves_interrupted_runs_to_resume_and_says_so(tmp_path: Path, job: Path) -> None:
    db = str(tmp_path / "w.db")
    assert cli("submit", str(job), "--db", db).code == 0
    store = open_store(db)
    (claimed,) = store.claim_runs("someone", limit=1, lease_seconds=60)
    store.release_runs("someone", [claimed.id], "interrupted")
    store.close()
    code, out, err = cli("work", "--db", db, "--inline", "-q")
    assert code == 0, err
    assert "worked 1 run to the end" in out
    assert "1 interrupted run left alone: evoplat resume --db" in out
    code, out, err = cli("resume", "--db", db, "--inline", "-q")
    assert code == 0 and "worked 1 run to the end" in out, err
    store = open_store(db)
    assert {r.status for r in store.runs()} == {"finished"}
    store.close()


@pytest.mark.parametrize(
    "given",
    [
        "postgres://postgres@127.0.0.1:5432/test",
        "postgresql://postgres@127.0.0.1:5432/test",
        "postgres+psycopg://postgres@127.0.0.1:5432/test",
    ],
)
def test_postgres_urls_as_other_tools_write_them(given: str) -> None:
    assert resolve_url(given) == "postgresql+psycopg://postgres@127.0.0.1:5432/test"


@pytest.mark.postgres
def test_a_postgres_url_opens_the_server(postgres_url: str) -> None:
    plain = postgres_url.replace("postgresql+psycopg://", "postgres://")
    code, out, err = cli("db", "upgrade", "--db", plain)
    assert code == 0, err
    code, out, err = cli("db", "check", "--db", plain)
    assert code == 0 and "up to date" in out, err


def test_a_mistyped_key_gets_the_likely_one(job: Path) -> None:
    code, _, err = cli("run", str(job), "--set", "family.p_morphologi=0.1", "--inline")
    assert code == 2 and "did you mean p_morphology?" in err
    assert "known keys" not in err
    code, _, err = cli("run", str(job), "--set", "famly.segments=3", "--inline")
    assert code == 2 and "did you mean family.?" in err
    code, _, err = cli("run", str(job), "--set", "family.zzzzqq=1", "--inline")
    assert code == 2 and "known keys: " in err


def _all_commands() -> list[list[str]]:
    import typer.main

    group = typer.main.get_command(app)
    found: list[list[str]] = []

    def walk(command: object, path: list[str]) -> None:
        commands = getattr(command, "commands", None)
        if commands:
            for name, sub in commands.items():
                walk(sub, [*path, name])
        else:
            found.append(path)

    walk(group, [])
    return found


def test_every_help_is_in_one_style_and_ends_with_examples(tmp_path: Path) -> None:
    commands = _all_commands()
    assert len(commands) >= 15
    outcomes = run_all([[*path, "-h"] for path in commands], cwd=tmp_path)
    for path, outcome in zip(commands, outcomes, strict=True):
        text = outcome.stdout
        assert outcome.code == 0, (path, outcome.stderr)
        assert not re.search(r"(--[\w-]+|^  [A-Z_]+) <", text, re.MULTILINE), (path, text)
        assert "{" not in text.splitlines()[0], (path, text)  # Usage: evoplat run [OPTIONS] JOB
        assert "evoplat " in text.rstrip().splitlines()[-1], (path, text)
        assert "Examples:" in text, path
        assert "-h, --help" in text, path


BAD = [
    (["export", "x", "--out", "o", "--format", "xlsx"], "--format: 'xlsx' is not one of"),
    (["run", "j.toml", "--workers", "abc"], "--workers 'abc': expected a whole number"),
    (["run", "j.toml", "--workers", "0"], "--workers '0': must be at least 1"),
    (["show", "abc"], "RUN_ID: expected a whole number"),
    (["show"], "missing RUN_ID"),
    (["run", "--set"], "--set needs a value (see: evoplat run --help)"),
    (["nosuch"], "no such command 'nosuch'"),
    (["status", "--bogus"], "no such option: --bogus"),
    (["db", "upgrade", "extra"], "extra argument: extra"),
]


def test_usage_errors_are_one_plain_line(tmp_path: Path) -> None:
    outcomes = run_all([args for args, _ in BAD], cwd=tmp_path)
    for (args, says), outcome in zip(BAD, outcomes, strict=True):
        line = assert_one_error_line(outcome, 2, says)
        for leak in ("Value error", "Input should", "Invalid value for", "Error:"):
            assert leak not in line, (args, line)


@pytest.mark.slow
@pytest.mark.ray
def test_ray_and_pybullet_stay_out_of_the_terminal(tmp_path: Path) -> None:
    """A first local Ray makes its token quietly; PyBullet's build-time line is not shown."""
    home = tmp_path / "home"
    home.mkdir()
    job = tmp_path / "tiny.toml"
    job.write_text(tiny_job())
    env = {"HOME": str(home), "EVOPLAT_DB": str(tmp_path / "n.db")}
    genome = {"tau": [1] * 12, "alpha": [1] * 12, "initial": [-1] * 12}
    genome |= {"sensor_hidden": [], "hidden_hidden": [], "hidden_motor": []}
    (ran,) = run_all([["run", str(job), "--workers", "1", "-q"]], cwd=tmp_path, env=env)
    assert ran.code == 0, ran.stderr
    assert "token" not in ran.stderr.lower() and ran.stderr.strip() == "", ran.stderr
    assert (home / ".ray" / "auth_token").stat().st_mode & 0o077 == 0
    exe = evoplat_exe()
    proc = subprocess.run(
        [exe, "evaluate", "assembly", "--set", "steps=5"],
        input=json.dumps(genome) + "\n",
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=os.environ | env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and "pybullet" not in proc.stdout
    assert "f_p" in json.loads(proc.stdout)


def test_an_age_pareto_objective_is_the_one_status_reports(tmp_path: Path) -> None:
    """age-pareto names its performance metric ``objective`` (not ``objectives``)."""
    job = tmp_path / "ap.toml"
    job.write_text(
        '[experiment]\nname = "ap"\nseed = 3\ngenerations = 2\n'
        '[family]\nname = "grn"\nsize = 10\n'
        '[algorithm]\nname = "age-pareto"\npopulation = 6\nobjective = "connections"\n'
    )
    db = str(tmp_path / "ap.db")
    assert cli("run", str(job), "--db", db, "--inline", "-q").code == 0
    code, out, _ = cli("status", "--db", db, "--json")
    (run,) = json.loads(out)
    assert code == 0 and run["objective"] == "connections"
    assert isinstance(run["best_connections"], float)
