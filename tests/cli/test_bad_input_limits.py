"""Jobs above the documented limits (docs/job-files.md#limits) are refused by `run` and
`submit` with one line naming the key, exit status 2 and nothing written - also the 5-axis x
40-value sweep of issue 10 that once grew `submit` past 3.6 GB."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from conftest import write_job
from console_script import Outcome, assert_one_error_line, cli, evoplat_exe, tree
from sample_jobs import tiny_job

JOB = tiny_job("limits")

AXES = ["family.p_morphology", "family.p_modify", "family.p_insert", "family.insert_delete_ratio"]
FORTY = "[" + ", ".join(str(i / 40) for i in range(40)) + "]"


def huge_sweep(axes: list[str]) -> str:
    """JOB with a sweep of 40 values on each of ``axes``."""
    return JOB + "\n[sweep]\n" + "".join(f'"{key}" = {FORTY}\n' for key in axes)


def run_measured(args: list[str], cwd: Path, out: Path) -> tuple[Outcome, int]:
    """Run the console script; its outcome and its peak resident memory in kB (its own, from
    wait4, not another child's)."""
    exe = evoplat_exe()
    with open(out / "stdout", "w+") as stdout, open(out / "stderr", "w+") as stderr:
        proc = subprocess.Popen([exe, *args], cwd=cwd, stdout=stdout, stderr=stderr)
        deadline = time.monotonic() + 120  # a guard against a hang, not a measurement
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                proc.kill()
                proc.wait()
                pytest.fail("evoplat submit did not finish")
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)
        stdout.seek(0)
        stderr.seek(0)
        return Outcome(proc.returncode, stdout.read(), stderr.read()), usage.ru_maxrss


def test_a_submit_of_a_hundred_million_grid_points_is_one_line_and_stays_small(
    tmp_path: Path,
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    job = write_job(work, huge_sweep([*AXES, "algorithm.p_cc"]), "huge.toml")
    before = tree(work)
    outcome, peak_kb = run_measured(
        ["submit", str(job), "--db", str(work / "runs.db")], work, tmp_path
    )
    line = assert_one_error_line(
        outcome,
        2,
        "huge.toml: sweep: 102400000 grid points (40 x 40 x 40 x 40 x 40 values)",
        "more than the limit of 100000",
    )
    assert "docs/job-files.md#limits" in line
    assert tree(work) == before  # no database, nothing else
    # The refusal came before any grid point was made (making them took over 3.6 GB): a bound
    # on memory, not on time.
    assert peak_kb < 1024 * 1024, f"{peak_kb} kB"


CASES = [
    # (id, key, a value above its limit, what the line says)
    ("replicates", "experiment.replicates", "100001", "expected an integer >= 1 and <= 100000"),
    (
        "generations",
        "experiment.generations",
        "10000001",
        "expected an integer >= 0 and <= 10000000",
    ),
    (
        "population",
        "algorithm.population",
        str(10**12),
        "expected an integer >= 2 and <= 10000, got 1000000000000",
    ),
    ("genome size", "family.segments", "41", "expected an integer >= 1 and <= 40"),
    ("evaluation length", "family.time_span", "1e9", "1e+10 RK4 steps, more than the limit"),
    ("runs", "experiment.replicates", "100000", "= 1100000 runs, more than the limit of 1000000"),
]
ELEVEN = '\n[sweep]\n"algorithm.p_cc" = [' + ", ".join(str(i / 10) for i in range(11)) + "]\n"


@pytest.mark.parametrize("how", ["file", "--set"])
@pytest.mark.parametrize("command_", ["run", "submit"])
@pytest.mark.parametrize("key, value, says", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_limit_is_one_line_naming_the_key(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    command_: str,
    how: str,
    key: str,
    value: str,
    says: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    body = JOB + ELEVEN if says.startswith("= ") else JOB
    extra: list[str] = []
    if how == "file":
        table, _, name = key.partition(".")
        lines = [line for line in body.splitlines() if not line.startswith(f"{name} =")]
        body = "\n".join(lines).replace(f"[{table}]", f"[{table}]\n{name} = {value}", 1)
    else:
        extra = ["--set", f"{key}={value}"]
    job = write_job(tmp_path, body, "big.toml")
    before = tree(tmp_path)
    args = [command_, str(job), "--db", str(tmp_path / "runs.db"), *extra]
    if command_ == "run":
        args += ["--inline", "-q"]
    line = assert_one_error_line(cli(*args), 2, f"big.toml: {key}: ", says)
    assert "\n" not in line
    assert tree(tmp_path) == before


@pytest.mark.parametrize("command_", ["run", "submit"])
def test_a_sweep_given_with_set_counts_too(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command_: str
) -> None:
    monkeypatch.chdir(tmp_path)
    # 40^3 = 64000 grid points are allowed; a fourth axis of 40 with --set is not.
    job = write_job(tmp_path, huge_sweep(AXES[:3]), "big.toml")
    before = tree(tmp_path)
    args = [command_, str(job), "--db", "runs.db", "--set", f"sweep.algorithm.p_cc={FORTY}"]
    if command_ == "run":
        args += ["--inline", "-q"]
    assert_one_error_line(cli(*args), 2, "big.toml: sweep: 2560000 grid points")
    assert tree(tmp_path) == before
    assert os.listdir(tmp_path) == ["big.toml"]
