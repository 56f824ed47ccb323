"""Job files that a validation let through to fail later, or that made the parser recurse until
Python gave up, are refused with one line and exit status 2 before anything is written: a
sweep key that goes through a parameter's value as if it were a table
(``"experiment.generations.x"``), arrays or tables nested thousands deep (in the file, in a
``--set`` value), and deeply nested JSON on ``evoplat evaluate``'s stdin.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evoplat.errors import JobFileError
from evoplat.jobs import MAX_NESTING, parse_job

from conftest import write_job
from console_script import assert_one_error_line, cli, tree
from sample_jobs import TINY_JOB

DEEP = 5_000
"""Levels of a deeply nested array: far more than Python recurses."""


def experiments(db: str) -> list[str]:
    """The names of the experiments in ``db`` (which must exist)."""
    out = cli("status", "--db", db, "--json")
    assert out.code == 0, out.stderr
    return sorted({r["experiment"] for r in json.loads(out.stdout)})


def refused(tmp_path: Path, args: list[str], *says: str) -> str:
    """``evoplat ARGS`` says one error line holding ``says``, exit status 2, and writes no
    file (no database either) in ``tmp_path``, where ``--db`` points."""
    before = tree(tmp_path)
    line = assert_one_error_line(cli(*args, "--db", str(tmp_path / "new.db")), 2, *says)
    assert tree(tmp_path) == before, "a file was written"
    return line


# -- sweep keys through a value ----------------------------------------------------------------

THROUGH_A_VALUE = {
    "experiment.generations.x": ('"experiment.generations.x" = [1, 2]', "experiment.generations"),
    "family.segments.x": ("[sweep.family.segments]\nx = [3, 5]", "family.segments"),
    "algorithm.population.a.b": ('"algorithm.population.a.b" = [6, 8]', "algorithm.population"),
}
"""Sweep key -> how the job writes it, and the parameter it goes through."""

THROUGH_SWEEP = '\n[sweep]\n"experiment.generations.x" = [1, 2]\n'


@pytest.mark.parametrize("key", list(THROUGH_A_VALUE), ids=list(THROUGH_A_VALUE))
@pytest.mark.parametrize("command", ["submit", "run"])
def test_a_sweep_key_through_a_value_is_refused_before_the_database(
    key: str, command: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    written, through = THROUGH_A_VALUE[key]
    job = write_job(tmp_path, TINY_JOB + "\n[sweep]\n" + written + "\n")
    refused(
        tmp_path,
        [command, str(job), *(["--inline", "-q"] if command == "run" else [])],
        f"sweep.{key}",
        f"{through} is a parameter, not a table",
    )


def test_a_sweep_key_through_a_value_from_set_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    job = write_job(tmp_path, TINY_JOB)
    args = ["submit", str(job), "--set", "sweep.experiment.generations.x=[1, 2]"]
    refused(tmp_path, args, "sweep.experiment.generations.x", "not a table")


def test_on_postgres_no_experiment_is_created(postgres_url: str, tmp_path: Path) -> None:
    plain = write_job(tmp_path, TINY_JOB, "plain.toml")
    assert cli("submit", str(plain), "--db", postgres_url).code == 0
    job = write_job(tmp_path, TINY_JOB.replace('"tiny"', '"swept"') + THROUGH_SWEEP)
    assert_one_error_line(
        cli("submit", str(job), "--db", postgres_url), 2, "sweep.experiment.generations.x"
    )
    assert experiments(postgres_url) == ["tiny"]


def test_the_sweep_keys_that_name_one_parameter_still_pass() -> None:
    sweep = '\n[sweep]\n"experiment.generations" = [1, 2]\n"family.p_morphology" = [0.0, 0.5]\n'
    spec = parse_job(TINY_JOB + sweep + "[sweep.algorithm]\npopulation = [6, 8]\n")
    assert list(spec.sweep) == [
        "experiment.generations",
        "family.p_morphology",
        "algorithm.population",
    ]
    for table in ("family = [1, 2]", '"family." = [1, 2]', "experiment = [1, 2]"):
        with pytest.raises(JobFileError, match="cannot sweep this key"):
            parse_job(TINY_JOB + "\n[sweep]\n" + table + "\n")


# -- nesting ---------------------------------------------------------------------------------


def nested(depth: int, inner: str = "1") -> str:
    return "[" * depth + inner + "]" * depth


DEEP_JOBS = {
    "array": TINY_JOB.replace("segments = 3", f"segments = {nested(DEEP)}"),
    "inline table": TINY_JOB.replace(
        "segments = 3", "segments = " + "{a = " * DEEP + "1" + "}" * DEEP
    ),
    "sweep tables": TINY_JOB + "\n[sweep" + ".a" * 3_000 + "]\nx = [1]\n",
    "array below the recursion limit": TINY_JOB.replace(
        "segments = 3", f"segments = {nested(MAX_NESTING + 1)}"
    ),
}


@pytest.mark.parametrize("body", list(DEEP_JOBS.values()), ids=list(DEEP_JOBS))
def test_a_job_nested_too_deeply_is_one_line(
    body: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    job = write_job(tmp_path, body)
    line = refused(tmp_path, ["submit", str(job)], "nested more than 64 levels deep")
    assert len(line) < 300


def test_a_set_value_nested_too_deeply_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    job = write_job(tmp_path, TINY_JOB)
    for value in (nested(DEEP), nested(MAX_NESTING + 1)):
        args = ["submit", str(job), "--set", f"family.segments={value}"]
        line = refused(tmp_path, args, "--set family.segments=[[[", "nested more than 64")
        assert len(line) < 300


def test_nesting_within_the_limit_is_not_refused_for_its_depth() -> None:
    with pytest.raises(JobFileError) as caught:
        parse_job(TINY_JOB.replace("segments = 3", f"segments = {nested(MAX_NESTING - 2)}"))
    assert "nested" not in str(caught.value) and "family.segments" in str(caught.value)


# -- evaluate's stdin ------------------------------------------------------------------------


ARROWBOT = ["evaluate", "arrowbot", "--set", "segments=3"]


@pytest.mark.parametrize(
    "line",
    [
        nested(DEEP),
        '{"morphology": ' + nested(DEEP, "3") + ', "controller": []}',
        '{"morphology": ' + nested(MAX_NESTING + 1, "3") + ', "controller": []}',
        '{"a": ' * DEEP + "1" + "}" * DEEP,
    ],
    ids=["array", "in a genome", "below the recursion limit", "objects"],
)
def test_evaluate_refuses_deep_json_with_one_line(line: str) -> None:
    good = json.dumps({"morphology": [1, 2, 3], "controller": [0] * 18})
    out = cli(*ARROWBOT, input=f"{good}\n{line}\n")
    error = assert_one_error_line(out, 2, "stdin line 2", "nested more than 64 levels deep")
    assert len(error) < 300


def test_evaluate_refuses_a_deep_set_value_with_one_line() -> None:
    out = cli("evaluate", "arrowbot", "--set", f"segments={nested(DEEP)}", input="")
    error = assert_one_error_line(out, 2, "--set segments=[[[", "nested more than 64")
    assert len(error) < 300
