"""One-line errors and safe suggestions (issue 22, items 10 and 12).

- A bounded number option given ``nan``, ``inf`` or ``-inf`` says it must be a finite number
  (``--lease-seconds nan`` said "must be at most 86400").
- The ``evoplat export ... --out results/NAME`` that ``run`` suggests stays inside
  ``results/`` whatever the experiment's name holds.
- The message of an experiment held by several drivers reads "wait until they are done".
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path, PurePosixPath
from types import SimpleNamespace

import pytest

from evoplat.errors import InputError
from evoplat.store import _admin

from conftest import write_job
from console_script import assert_one_error_line, cli
from sample_jobs import tiny_job

NOT_FINITE = ["nan", "NaN", "inf", "-inf", "Infinity", "+inf", "1e999"]


def _commands(tmp_path: Path) -> dict[str, list[str]]:
    """Each command that takes ``--lease-seconds``, with what else it needs."""
    job = write_job(tmp_path, tiny_job())
    db = str(tmp_path / "runs.db")
    return {
        "run": ["run", str(job), "--inline", "--db", db],
        "work": ["work", "--inline", "--db", db],
        "resume": ["resume", "--inline", "--db", db],
    }


@pytest.mark.parametrize("command", ["run", "work", "resume"])
@pytest.mark.parametrize("value", NOT_FINITE)
def test_a_lease_that_is_not_a_finite_number_is_one_line(
    tmp_path: Path, command: str, value: str
) -> None:
    args = _commands(tmp_path)[command]
    out = cli(*args, f"--lease-seconds={value}")
    assert_one_error_line(
        out,
        2,
        f"--lease-seconds {value!r}: must be a finite number",
        f"(see: evoplat {command} --help)",
    )
    assert "at most" not in out.stderr and "at least" not in out.stderr
    assert not (tmp_path / "runs.db").exists()


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_a_lease_as_a_separate_argument_too(tmp_path: Path, value: str) -> None:
    out = cli(*_commands(tmp_path)["run"], "--lease-seconds", value)
    assert_one_error_line(out, 2, f"--lease-seconds {value!r}: must be a finite number")


@pytest.mark.parametrize(
    ("value", "says"),
    [("1e6", "must be at most 86400"), ("0.5", "must be at least 1"), ("x", "expected a number")],
)
def test_other_bad_leases_say_what_they_said(tmp_path: Path, value: str, says: str) -> None:
    out = cli(*_commands(tmp_path)["run"], f"--lease-seconds={value}")
    assert_one_error_line(out, 2, f"--lease-seconds {value!r}: {says}")


# -- the suggested export folder (item 12) -----------------------------------------------------

SAFE = re.compile(r"[A-Za-z0-9._-]+")


@pytest.mark.parametrize(
    ("name", "folder"),
    [
        ("../../escape", "results/escape"),
        ("a/b", "results/a-b"),
        ("-/../x", "results/x"),
        ("..", "results/experiment"),
        (".hidden run", "results/hidden-run"),
        ("$(touch x) é", "results/touch-x---"),
    ],
)
def test_the_suggested_export_folder_is_one_name_inside_results(
    tmp_path: Path, name: str, folder: str
) -> None:
    job = write_job(tmp_path, tiny_job(replicates=1, generations=1))
    db = str(tmp_path / "runs.db")
    code, stdout, stderr = cli("run", str(job), "--inline", "-q", "--db", db, "--name", name)
    assert code == 0, stderr
    (line,) = [line for line in stdout.splitlines() if line.startswith("  evoplat export ")]
    words = shlex.split(line)
    assert words[:3] == ["evoplat", "export", name]  # the name itself, quoted to paste
    out = words[words.index("--out") + 1]
    parts = PurePosixPath(out).parts
    assert len(parts) == 2 and parts[0] == "results", line
    assert SAFE.fullmatch(parts[1]) and parts[1][0] not in ".-", line
    assert out == folder


def test_a_plain_name_is_suggested_as_it_is(tmp_path: Path) -> None:
    job = write_job(tmp_path, tiny_job(name="fig-3.5_a", replicates=1, generations=1))
    code, stdout, stderr = cli("run", str(job), "--inline", "-q", "--db", str(tmp_path / "r.db"))
    assert code == 0, stderr
    assert "  evoplat export fig-3.5_a --out results/fig-3.5_a --db " in stdout


# -- "until them is done" ----------------------------------------------------------------------


def _held(run_id: int, owner: str) -> SimpleNamespace:
    return SimpleNamespace(id=run_id, status="running", lease_owner=owner, lease_expires_at=None)


@pytest.mark.parametrize(
    ("owners", "says"),
    [
        (["driver-a"], "stop it (Ctrl-C or SIGTERM) or wait until it is done"),
        (["driver-a", "driver-b"], "stop them (Ctrl-C or SIGTERM) or wait until they are done"),
    ],
)
def test_held_runs_say_who_to_wait_for_in_good_english(owners: list[str], says: str) -> None:
    experiment = SimpleNamespace(name="tiny", id=1)
    runs = [_held(i + 1, owner) for i, owner in enumerate(owners)]
    with pytest.raises(InputError) as raised:
        _admin._refuse_held(experiment, runs, 0.0, [])
    assert says in str(raised.value)
    assert "them is" not in str(raised.value)
