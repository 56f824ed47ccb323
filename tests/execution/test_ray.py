"""Runs through a real local Ray: the same results as in-process, failures reported."""

from __future__ import annotations

from pathlib import Path

import pytest

from evoplat.driver import Driver, submit
from evoplat.errors import ClusterUnavailableError
from evoplat.execution import InlineExecutor, ray_executor
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results

pytestmark = [pytest.mark.slow, pytest.mark.ray]


def work(url: str, job: Path, executor: object, overrides: list[str]) -> None:
    store = open_store(url)
    exp, _ = submit(store, load_job(job, overrides))
    summary = Driver(store, executor).work(experiment_id=exp.id)  # type: ignore[arg-type]
    assert len(summary.finished) == len(store.runs(exp.id))
    store.close()


@pytest.mark.parametrize("unit", ["segment", "generation"])
def test_a_sweep_through_ray_records_what_inline_records(
    ray_cluster: None, db_url: str, tmp_path: Path, small_job: Path, unit: str
) -> None:
    reference = f"sqlite:///{tmp_path / 'inline.db'}"
    work(reference, small_job, InlineExecutor(), [f"execution.unit={unit}"])
    executor = ray_executor()
    assert executor.workers == 2
    work(db_url, small_job, executor, [f"execution.unit={unit}"])
    executor.close()
    assert_same_results(reference, db_url)


GRN_JOB = """
[experiment]
name = "grn-ray"
seed = 2
replicates = 2
generations = 40

[family]
name = "grn"
size = 8

[algorithm]
name = "stochastic-pareto"
population = 24
p_cc = 0.25
tie_break = "none"

[sweep]
"family.initial" = ["random", "sparse"]
"""


@pytest.mark.parametrize("unit", ["segment", "generation"])
def test_a_grn_sweep_through_ray_records_what_inline_records(
    ray_cluster: None, db_url: str, tmp_path: Path, unit: str
) -> None:
    job = write_job(tmp_path, GRN_JOB)
    reference = f"sqlite:///{tmp_path / 'inline.db'}"
    work(reference, job, InlineExecutor(), [f"execution.unit={unit}"])
    executor = ray_executor()
    work(db_url, job, executor, [f"execution.unit={unit}"])
    executor.close()
    assert_same_results(reference, db_url)


def test_failing_evaluations_on_ray_are_retried_recorded_and_fail_the_run(
    ray_cluster: None, sqlite_url: str, tmp_path: Path
) -> None:
    job = write_job(
        tmp_path,
        """
        [experiment]
        name = "failing"
        generations = 3
        [family]
        name = "stubs:family"
        fail_always = true
        [algorithm]
        name = "stochastic-pareto"
        population = 4
        [execution]
        unit = "generation"
        max_attempts = 2
    """,
    )
    store = open_store(sqlite_url)
    exp, _ = submit(store, load_job(job))
    executor = ray_executor()
    summary = Driver(store, executor).work(experiment_id=exp.id)
    executor.close()
    (run,) = store.runs(exp.id)
    assert run.status == "failed" and summary.failed == [run.id]
    failures = list(store.rows("failures", [run.id]))
    assert {f[3] for f in failures} == {1, 2}
    assert all("ValueError" in f[5] for f in failures)
    assert all(f[4] != "unknown" for f in failures)
    store.close()


def test_an_address_that_does_not_answer_fails_fast() -> None:
    with pytest.raises(ClusterUnavailableError, match=r"no Ray cluster answers at 127\.0\.0\.1:1"):
        from evoplat.execution._ray import _check_reachable

        _check_reachable("127.0.0.1:1")
    with pytest.raises(ClusterUnavailableError, match="HOST:PORT"):
        from evoplat.execution._ray import _check_reachable

        _check_reachable("nonsense")
