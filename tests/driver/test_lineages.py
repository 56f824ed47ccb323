"""Lineages through the driver and the store (SQLite and Postgres): a scaffolding-lineages
sweep on the stand-in scaffolded family records every lineage with its coefficients, born and
ended generation, in the generation's transaction; every genome names a recorded lineage; a
stopped and resumed run records exactly what an uninterrupted one does, lineages included."""

from __future__ import annotations

import json
from pathlib import Path

import evoplat.analysis as ea
from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results
from driver_runs import Hook, run_job

JOB = """
[experiment]
name = "lineages"
seed = 8
replicates = 2
generations = 30

[family]
name = "scaffolded"

[algorithm]
name = "scaffolding-lineages"
population = 10
new_lineage_every = 3
turning = "{turning}"
"""


def test_lineages_are_recorded_with_their_genomes(db_url: str, tmp_path: Path) -> None:
    job = write_job(tmp_path, JOB.format(turning="smooth"))
    exp, summary = run_job(db_url, job)
    assert len(summary.finished) == 2
    store = open_store(db_url)
    try:
        for run in store.runs(exp.id):
            lineages = {row[1]: row for row in store.rows("lineages", [run.id])}
            genomes = list(store.rows("genomes", [run.id]))
            # Lineage 0 and one every 3 generations (generations 3, 6, ..., 30).
            assert sorted(lineages) == list(range(11))
            for _run, lid, born, ended, parent, origin, data in lineages.values():
                assert born == (0 if lid == 0 else 3 * lid)
                assert origin == (
                    "initial" if lid == 0 else "random" if lid % 2 == 1 else "coefficients-mutated"
                )
                assert (parent is None) == (origin != "coefficients-mutated")
                assert len(json.loads(str(data))["coefficients"]) == 2
                assert ended is None or ended > born
            assert any(row[3] is not None for row in lineages.values()), "none was discarded"
            for g in genomes:
                lid, birth = g[4], g[5]
                assert lid in lineages and lineages[lid][2] <= birth  # type: ignore[operator]
            # A discarded lineage has no member in any later population.
            by_id = {g[1]: g[4] for g in genomes}
            for _run, generation, _pos, gid, _front in store.rows("population", [run.id]):
                ended = lineages[by_id[gid]][3]
                assert ended is None or generation < ended  # type: ignore[operator]
    finally:
        store.close()
    frame = ea.lineages_frame(db_url, "lineages")
    assert len(frame) == 22 and {"coefficient_0", "coefficient_1", "origin"} <= set(frame.columns)


def test_a_stopped_and_resumed_run_records_the_same_lineages(db_url: str, tmp_path: Path) -> None:
    job = write_job(tmp_path, JOB.format(turning="abrupt"))
    straight = f"sqlite:///{tmp_path / 'straight.db'}"
    run_job(straight, job)
    store = open_store(db_url)
    exp, _ = submit(store, load_job(job))
    holder: list[Driver] = []
    driver = Driver(
        store, InlineExecutor(), progress=Hook(after=17, action=lambda r: holder[0].stop())
    )
    holder.append(driver)
    first = driver.work(experiment_id=exp.id)
    assert first.stopped and first.interrupted
    again = Driver(store, InlineExecutor()).work(experiment_id=exp.id, statuses=("interrupted",))
    assert sorted(again.finished) == sorted(first.interrupted)
    assert {r.status for r in store.runs(exp.id)} == {"finished"}
    store.close()
    assert_same_results(straight, db_url)
