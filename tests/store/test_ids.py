"""Ids are 64-bit on both backends (Postgres since migration 0004): runs, experiments and
genomes with ids beyond 2^31 are written and read like any other, and an id from a user beyond
what a database can hold (or below 1) names no run: "no run" and exit status 2, never a
database error."""

from __future__ import annotations

from pathlib import Path

import pytest
import sqlalchemy as sa

from evoplat.driver import Driver, submit
from evoplat.errors import NotFoundError
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store

from console_script import assert_one_error_line, cli
from dbdump import execute, query

BIG = 5 * 2**32
"""An id beyond 32 bits (signed or not)."""

EDGES = (0, -1, 2**31, 3_000_000_000, 2**63 - 1, 2**63, 10**30)
"""Run ids that name nothing in a database of a few runs, at and beyond every integer edge."""


def start_ids_at(url: str, first: int) -> None:
    """Make the next experiment and run ids at least ``first``: a placeholder experiment and
    run with ids ``first - 1`` (SQLite gives the next rowid after the largest; Postgres's
    sequences are moved there too)."""
    execute(
        url,
        "INSERT INTO experiments (id, name, spec, code_version, seed, created_at) "
        f"VALUES ({first - 1}, 'placeholder', '{{}}', 'x', 1, 0)",
        "INSERT INTO runs (id, experiment_id, point_index, replicate, seed, params, point, "
        f"status, generations, created_at) VALUES ({first - 1}, {first - 1}, 0, 0, 1, '{{}}', "
        "'{}', 'finished', 1, 0)",
    )
    if not url.startswith("sqlite"):
        execute(
            url,
            *(
                f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), {first - 1})"
                for table in ("experiments", "runs", "evaluation_failures")
            ),
        )


def test_runs_with_ids_beyond_32_bits_are_worked_and_read(db_url: str, small_job: Path) -> None:
    store = open_store(db_url)
    try:
        start_ids_at(db_url, BIG)
        exp, _ = submit(store, load_job(small_job))
        runs = store.runs(exp.id)
        assert exp.id == BIG and runs[0].id == BIG
        summary = Driver(store, InlineExecutor()).work(experiment_id=exp.id)
        assert sorted(summary.finished) == [r.id for r in runs]
        assert store.experiment(str(BIG)).name == exp.name
        run = store.run(runs[-1].id)
        assert run.status == "finished" and run.id > BIG
        assert {r[0] for r in store.rows("genomes", [run.id])} == {run.id}
    finally:
        store.close()


def test_genome_ids_beyond_32_bits_are_stored_and_read(db_url: str, small_job: Path) -> None:
    """A run may hold more than 2^31 genomes within the limits: such ids are stored, found,
    followed through their parents and expanded by the views."""
    store = open_store(db_url)
    try:
        exp, _ = submit(store, load_job(small_job))
        Driver(store, InlineExecutor()).work(experiment_id=exp.id)
        run = store.runs(exp.id)[0]
        (data,) = query(db_url, f"SELECT data FROM genomes WHERE run_id = {run.id} LIMIT 1")[0]
        gen = run.generations + 1
        engine = sa.create_engine(db_url)
        try:
            with engine.begin() as conn:
                conn.execute(
                    sa.text(
                        "INSERT INTO genomes (run_id, genome_id, local_id, parent_id, "
                        "lineage_id, birth_generation, operator, data, metrics) VALUES "
                        "(:run, :id, :id, :parent, :id, :gen, 'copy', :data, '{}')"
                    ).bindparams(
                        sa.bindparam("id", type_=sa.BigInteger),
                        sa.bindparam("parent", type_=sa.BigInteger),
                    ),
                    [
                        {"id": BIG, "parent": 0, "run": run.id, "gen": gen, "data": data},
                        {"id": BIG + 1, "parent": BIG, "run": run.id, "gen": gen, "data": data},
                    ],
                )
                conn.execute(
                    sa.text(
                        "INSERT INTO generations (run_id, generation, population_size, "
                        "front_size, children, best_genome_id, summary, population, front, "
                        f"recorded_at) VALUES ({run.id}, {gen}, 2, 1, 2, {BIG + 1}, '{{}}', "
                        f"'[{BIG}, {BIG + 1}]', '[{BIG + 1}]', 0)"
                    )
                )
        finally:
            engine.dispose()
        with store.snapshot() as reader:
            assert [g.genome_id for g in reader.genomes(run.id, [BIG + 1, BIG])] == [BIG + 1, BIG]
            chain = [g.genome_id for g in reader.ancestry(run.id, BIG + 1)]
            assert chain[:2] == [BIG + 1, BIG] and chain[-1] == 0
            assert reader.members(run.id, gen) == ([BIG, BIG + 1], [BIG + 1], BIG + 1)
        assert query(
            db_url,
            f"SELECT genome_id, in_front FROM population WHERE run_id = {run.id} "
            f"AND generation = {gen} ORDER BY position",
        ) == [(BIG, False), (BIG + 1, True)]
        assert query(
            db_url, f"SELECT genome_id FROM fronts WHERE run_id = {run.id} AND generation = {gen}"
        ) == [(BIG + 1,)]
    finally:
        store.close()


def test_ids_at_every_edge_name_nothing(db_url: str, small_job: Path) -> None:
    store = open_store(db_url)
    try:
        exp, _ = submit(store, load_job(small_job))
        run = store.runs(exp.id)[0]
        for edge in EDGES:
            with pytest.raises(NotFoundError, match=f"no run {edge}"):
                store.run(edge)
            with pytest.raises(NotFoundError, match="no experiment"):
                store.experiment(edge)
            with pytest.raises(NotFoundError, match=f"has no genome {edge}"):
                store.genomes(run.id, [edge])
            with pytest.raises(NotFoundError, match=f"has no genome {edge}"):
                store.ancestry(run.id, edge)
            with pytest.raises(NotFoundError, match=f"has no generation {edge}"):
                store.members(run.id, edge)
        assert store.experiment(exp.name).id == exp.id
    finally:
        store.close()


@pytest.mark.parametrize("edge", ["0", "2147483648", "3000000000", str(2**63 - 1), str(2**63)])
def test_show_of_an_id_no_database_can_hold_is_no_such_run(db_url: str, edge: str) -> None:
    """As for any run that does not exist (`evoplat show 999`): one line, exit status 2."""
    open_store(db_url).close()
    assert_one_error_line(cli("show", "999", "--db", db_url), 2, "no run 999")
    assert_one_error_line(cli("show", edge, "--db", db_url), 2, f"no run {edge}")
