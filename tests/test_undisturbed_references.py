"""dbdump.undisturbed runs a job once per test run: later calls, from this process or another
of the run, get a copy of that database."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from evoplat.jobs import JobSpec

import dbdump
from conftest import write_job
from dbdump import assert_same_results, dump, undisturbed

JOB = """
[experiment]
name = "once"
seeds = [3, 4]
generations = 5

[family]
name = "counting"

[algorithm]
name = "stochastic-pareto"
population = 6
"""


@pytest.fixture
def runs(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> list[Path]:
    """The inline runs undisturbed starts (their databases), with its references in a folder
    of this test's own."""
    started: list[Path] = []
    run_inline = dbdump._run_inline

    def counted(path: Path, job: JobSpec) -> None:
        started.append(path)
        run_inline(path, job)

    monkeypatch.setattr(dbdump, "_run_inline", counted)
    monkeypatch.setattr(dbdump, "_references", None)
    dbdump.keep_references_in(tmp_path / "references")
    return started


def test_a_job_runs_once_and_each_caller_gets_its_own_copy(
    runs: list[Path], tmp_path: Path
) -> None:
    job = write_job(tmp_path, JOB)
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
    first = undisturbed(tmp_path / "a", job)
    second = undisturbed(tmp_path / "b", job, "other.db")
    assert len(runs) == 1
    assert second == f"sqlite:///{tmp_path / 'b' / 'other.db'}" != first
    assert_same_results(first, second)
    assert {run["status"] for run in dump(second).values()} == {"finished"}


def test_another_job_is_run_for_itself(runs: list[Path], tmp_path: Path) -> None:
    one = undisturbed(tmp_path, write_job(tmp_path, JOB), "one.db")
    other = write_job(tmp_path, JOB.replace("seeds = [3, 4]", "seeds = [3, 5]"), "other.toml")
    two = undisturbed(tmp_path, other, "two.db")
    assert len(runs) == 2
    assert dump(one).keys() == dump(two).keys()
    assert dump(one) != dump(two)


def test_callers_at_the_same_time_wait_for_the_one_run(runs: list[Path], tmp_path: Path) -> None:
    job = write_job(tmp_path, JOB)
    urls: list[str] = []
    errors: list[BaseException] = []

    def call(index: int) -> None:
        folder = tmp_path / f"caller-{index}"
        folder.mkdir()
        try:
            urls.append(undisturbed(folder, job))
        except BaseException as error:
            errors.append(error)

    threads = [threading.Thread(target=call, args=(i,)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors, errors[0]
    assert len(runs) == 1 and len(urls) == 4
    for url in urls[1:]:
        assert_same_results(urls[0], url)


def test_a_reference_run_that_broke_off_is_not_taken_for_one(
    runs: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A reference run that ends half-way (its process killed, here: an error once the
    database has its first runs) leaves nothing that a later call takes for the reference."""
    job = write_job(tmp_path, JOB)
    run_inline = dbdump._run_inline

    def broken(path: Path, spec: JobSpec) -> None:
        run_inline(path, spec.renamed("half"))
        raise KeyboardInterrupt

    monkeypatch.setattr(dbdump, "_run_inline", broken)
    with pytest.raises(KeyboardInterrupt):
        undisturbed(tmp_path, job, "broken.db")
    monkeypatch.setattr(dbdump, "_run_inline", run_inline)
    url = undisturbed(tmp_path, job)
    assert [key[0] for key in dump(url)] == ["once", "once"]
