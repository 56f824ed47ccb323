"""Managing experiments in the store - delete, rename, requeue - on SQLite and on Postgres:
one transaction each, refused while a live driver holds a run of the experiment."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import sqlalchemy as sa

from evoplat.driver import Owner
from evoplat.errors import ExperimentExistsError, InputError, NotFoundError
from evoplat.records import (
    FailureRecord,
    GenerationRecord,
    GenomeRecord,
    LineageRecord,
    NewExperiment,
    NewRun,
)
from evoplat.store import SqlStore, open_store

from dbdump import query
from sample_jobs import run_params
from waiting import wait_until


def new_experiment(name: str, runs: int = 3) -> NewExperiment:
    document = {"experiment": {"name": name, "seed": 1}, "family": {"name": "arrowbot"}}
    return NewExperiment(
        name=name,
        spec={"document": document, "experiment": {"name": name, "seed": 1}},
        job_file="job.toml",
        code_version="test",
        seed=1,
        runs=tuple(NewRun(i, 0, 100 + i, run_params(name), {"family.x": i}) for i in range(runs)),
    )


def genome(gid: int, parent: int | None = None, gen: int = 0) -> GenomeRecord:
    return GenomeRecord(
        genome_id=gid,
        local_id=gid,
        parent_id=parent,
        lineage_id=0,
        birth_generation=gen,
        operator="init" if parent is None else "mutate",
        data=bytes([2, gid % 3, 1]),
        metrics={"error": 1.0 / (gid + 1)},
    )


def generation(run_id: int, g: int) -> GenerationRecord:
    """Generation ``g`` of a run: one new genome (two at generation 0), a lineage, a failure."""
    new = [genome(0), genome(1)] if g == 0 else [genome(g + 1, g, g)]
    ids = [x.genome_id for x in new]
    return GenerationRecord(
        run_id=run_id,
        generation=g,
        genome_rows=GenerationRecord.of(run_id, g, new, ids, ids, ids[-1], {}, {}).genome_rows,
        population=tuple(ids),
        front=tuple(ids[-1:]),
        best_genome_id=ids[-1],
        summary={"best_error": 0.5},
        checkpoint={"generation": g},
        failures=(FailureRecord(run_id, g, ids[0], 1, "host:1", "OSError: once"),),
        lineages=(LineageRecord(g, g, "random", None, {"coefficients": [1.0]}),),
    )


def worked(store: SqlStore, owner: str, run_id: int, generations: int) -> None:
    for g in range(generations):
        store.record_generation(owner, generation(run_id, g), 30)


def populate(store: SqlStore, name: str) -> list[int]:
    """An experiment of three runs with everything a run records: one finished, one failed
    after two generations, one queued; and a failure recorded outside a generation."""
    exp = store.create_experiment(new_experiment(name))
    a, b, _ = (r.id for r in store.runs(exp.id))
    claimed = store.claim_runs("me", limit=2, lease_seconds=30, experiment_id=exp.id)
    assert [r.id for r in claimed] == [a, b]
    worked(store, "me", a, 3)
    store.finish_run("me", a)
    worked(store, "me", b, 2)
    store.record_failures([FailureRecord(b, 2, None, 1, "host:1", "RuntimeError: boom")])
    store.fail_run("me", b, "evaluation failed 1 times: RuntimeError: boom")
    return [r.id for r in store.runs(exp.id)]


@pytest.fixture
def store(db_url: str) -> Iterator[SqlStore]:
    s = open_store(db_url)
    yield s
    s.close()


def tables_of(url: str) -> dict[str, set[str]]:
    """Every table and view of the database (but Alembic's), with its columns."""
    engine = sa.create_engine(url)
    try:
        inspector = sa.inspect(engine)
        names = inspector.get_table_names() + inspector.get_view_names()
        return {
            n: {c["name"] for c in inspector.get_columns(n)}
            for n in sorted(names)
            if n != "alembic_version"
        }
    finally:
        engine.dispose()


def rows_of(url: str, experiment_id: int, run_ids: list[int]) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every table (and view) that belongs to the experiment or its runs."""
    ids = ",".join(map(str, run_ids)) or "NULL"
    found: dict[str, list[tuple[Any, ...]]] = {}
    for table, columns in tables_of(url).items():
        if table == "experiments":
            where = f"id = {experiment_id}"
        elif "run_id" in columns:
            where = f"run_id IN ({ids})"
        else:
            # A table that neither is the experiments nor names a run: the delete (and this
            # test) must be told about it.
            assert "experiment_id" in columns, f"{table}: how does it belong to an experiment?"
            where = f"experiment_id = {experiment_id}"
        found[table] = sorted(query(url, f"SELECT * FROM {table} WHERE {where}"), key=repr)
    return found


def everything(url: str) -> dict[str, list[tuple[Any, ...]]]:
    return {t: sorted(query(url, f"SELECT * FROM {t}"), key=repr) for t in tables_of(url)}


def live_owner() -> str:
    """A lease owner naming this process, which is alive: its leases are a live driver's."""
    return str(Owner.this_process())


# -- delete ----------------------------------------------------------------------------------


def test_delete_leaves_no_row_of_the_experiment_and_the_others_untouched(
    store: SqlStore, db_url: str
) -> None:
    populate(store, "other-before")
    ids = populate(store, "doomed")
    populate(store, "other-after")
    doomed = store.experiment("doomed")
    held = rows_of(db_url, doomed.id, ids)
    assert all(held[t] for t in held), f"the test should fill every table: {held}"
    before_other = {
        t: [row for row in rows if row not in held[t]] for t, rows in everything(db_url).items()
    }

    deleted = store.delete_experiment(doomed.id)

    assert deleted == (doomed.id, "doomed", 3, 5, 7, 2, 5, 6)
    assert all(rows == [] for rows in rows_of(db_url, doomed.id, ids).values())
    assert everything(db_url) == before_other
    with pytest.raises(NotFoundError):
        store.experiment("doomed")
    assert [e.name for e in store.experiments()] == ["other-before", "other-after"]
    with pytest.raises(NotFoundError):
        store.delete_experiment(doomed.id)
    # The ids are gone for good: a new experiment does not inherit the deleted one's rows.
    fresh = store.create_experiment(new_experiment("doomed", runs=1))
    assert fresh.run_counts == {"queued": 1}
    assert store.genome_count([r.id for r in store.runs(fresh.id)]) == 0


# -- refused while a live driver holds a run --------------------------------------------------

OPERATIONS: dict[str, Callable[[SqlStore, int, list[str]], object]] = {
    "delete": lambda s, e, dead: s.delete_experiment(e, dead_holders=dead),
    "rename": lambda s, e, dead: s.rename_experiment(e, "renamed", dead_holders=dead),
    "requeue": lambda s, e, dead: s.requeue_runs(e, ("failed", "interrupted"), dead_holders=dead),
}


@pytest.mark.parametrize("operation", sorted(OPERATIONS))
def test_refused_while_a_live_driver_holds_a_run(
    store: SqlStore, db_url: str, operation: str
) -> None:
    ids = populate(store, "busy")
    exp = store.experiment("busy")
    owner = live_owner()
    (held,) = store.claim_runs(owner, limit=5, lease_seconds=600, experiment_id=exp.id)
    assert held.id == ids[2]
    before = everything(db_url)
    for check in (store.check_not_held, lambda e: OPERATIONS[operation](store, e, [])):
        with pytest.raises(InputError) as caught:
            check(exp.id)
        message = str(caught.value)
        assert f'experiment "busy" (id {exp.id}): run {held.id} is held by a live driver' in message
        assert "\n" not in message
    assert everything(db_url) == before
    # A holder known to be dead (same host, process gone) holds nothing, lease or not.
    store.check_not_held(exp.id, dead_holders=[owner])
    OPERATIONS[operation](store, exp.id, [owner])


@pytest.mark.parametrize("operation", sorted(OPERATIONS))
def test_a_run_whose_lease_expired_is_not_held(store: SqlStore, operation: str) -> None:
    populate(store, "stale")
    exp = store.experiment("stale")
    (run,) = store.claim_runs(live_owner(), limit=5, lease_seconds=0.05, experiment_id=exp.id)
    assert run.lease_expires_at is not None
    expires = run.lease_expires_at
    wait_until(lambda: store.clock() > expires, "the lease to expire")
    store.check_not_held(exp.id)
    OPERATIONS[operation](store, exp.id, [])


def test_unknown_experiments(store: SqlStore) -> None:
    store.create_experiment(new_experiment("here", runs=1))
    for call in (
        lambda: store.delete_experiment(999),
        lambda: store.rename_experiment(999, "x"),
        lambda: store.requeue_runs(999),
        lambda: store.check_not_held(999),
        lambda: store.delete_experiment(2**70),
    ):
        with pytest.raises(NotFoundError, match="no experiment"):
            call()


def test_delete_and_a_claim_never_both_win(db_url: str) -> None:
    """The check and the delete are one transaction: a driver claiming at the same moment
    either gets the runs (and the delete is refused) or finds none (and they are gone)."""
    setup = open_store(db_url)
    try:
        for attempt in range(12):
            exp = setup.create_experiment(new_experiment(f"race{attempt}", runs=4))
            outcome: dict[str, object] = {}
            start = threading.Barrier(2)

            def claim(exp_id: int = exp.id) -> None:
                s = open_store(db_url)
                try:
                    start.wait()
                    outcome["claimed"] = s.claim_runs(
                        live_owner(), limit=4, lease_seconds=600, experiment_id=exp_id
                    )
                finally:
                    s.close()

            def delete(exp_id: int = exp.id) -> None:
                s = open_store(db_url)
                try:
                    start.wait()
                    try:
                        outcome["deleted"] = s.delete_experiment(exp_id)
                    except InputError as exc:
                        outcome["refused"] = exc
                finally:
                    s.close()

            threads = [threading.Thread(target=claim), threading.Thread(target=delete)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(60)
            if "deleted" in outcome:
                assert outcome["claimed"] == [], outcome
                with pytest.raises(NotFoundError):
                    setup.experiment(exp.id)
            else:
                assert "held by a live driver" in str(outcome["refused"])
                assert len(outcome["claimed"]) == 4  # type: ignore[arg-type]
                assert setup.run_counts(exp.id) == {"running": 4}
    finally:
        setup.close()


@pytest.mark.slow
def test_postgres_a_run_row_locked_by_a_writing_driver_refuses_at_once(
    postgres_url: str,
) -> None:
    """A driver that hangs in the middle of a write keeps its run's row locked: the command
    is refused after a few seconds instead of waiting for ever."""
    store = open_store(postgres_url)
    engine = sa.create_engine(postgres_url)
    try:
        ids = populate(store, "locked")
        exp = store.experiment("locked")
        with engine.connect() as conn, conn.begin():
            conn.execute(sa.text(f"SELECT 1 FROM runs WHERE id = {ids[1]} FOR UPDATE"))
            # Refused while the lock is still held (this block holds it): the command did not
            # wait for the lock to go; a command that waited would hang here.
            with pytest.raises(InputError, match="being written by a driver that holds them"):
                store.delete_experiment(exp.id)
        assert store.experiment(exp.id).name == "locked"
    finally:
        engine.dispose()
        store.close()


# -- rename ----------------------------------------------------------------------------------


def test_rename(store: SqlStore) -> None:
    populate(store, "old")
    populate(store, "taken")
    exp = store.experiment("old")
    renamed = store.rename_experiment(exp.id, "new")
    assert (renamed.id, renamed.name) == (exp.id, "new")
    with pytest.raises(NotFoundError):
        store.experiment("old")
    assert store.experiment("new").id == exp.id
    # The stored job and the runs say the new name, as if submitted with --name new.
    assert renamed.spec["document"]["experiment"]["name"] == "new"
    assert renamed.spec["experiment"]["name"] == "new"
    assert {r.params["experiment"]["name"] for r in store.runs(exp.id)} == {"new"}
    assert all(r.experiment == "new" for r in store.runs(exp.id))
    # Everything else stays as it was.
    assert renamed.spec["document"]["family"] == {"name": "arrowbot"}
    assert [r.params["family"] for r in store.runs(exp.id)] == [run_params("x")["family"]] * 3
    assert store.rename_experiment(exp.id, "new") == renamed  # its own name: nothing to do

    with pytest.raises(ExperimentExistsError, match='an experiment named "taken" already'):
        store.rename_experiment(exp.id, "taken")
    for bad, says in [
        ("", "non-empty"),
        ("   ", "non-empty"),
        ("a\nb", "printable"),
        ("x" * 201, "at most 200"),
        ("42", "all digits"),
    ]:
        with pytest.raises(InputError, match=says):
            store.rename_experiment(exp.id, bad)
    assert store.experiment(exp.id).name == "new"
    assert store.experiment("taken").name == "taken"


# -- requeue ---------------------------------------------------------------------------------


def test_requeue_puts_failed_runs_back_where_they_stopped(store: SqlStore) -> None:
    finished, failed, queued = populate(store, "flaky")
    exp = store.experiment("flaky")
    before = store.run(failed)
    assert before.status == "failed" and before.error and before.finished_at

    (requeued,) = store.requeue_runs(exp.id)

    assert requeued.id == failed
    assert (requeued.status, requeued.error, requeued.finished_at) == ("queued", None, None)
    assert (requeued.lease_owner, requeued.lease_expires_at) == (None, None)
    assert requeued.started_at == before.started_at
    assert requeued.generation == 1  # what it recorded stays: it continues from there
    checkpoint = store.checkpoint(failed)
    assert checkpoint is not None and checkpoint.generation == 1
    assert {r.id: r.status for r in store.runs(exp.id)} == {
        finished: "finished",
        failed: "queued",
        queued: "queued",
    }
    assert store.requeue_runs(exp.id) == []  # nothing failed any more
    # A driver claims it and writes the generation after its checkpoint.
    claimed = store.claim_runs("driver", limit=1, lease_seconds=30, experiment_id=exp.id)
    assert [r.id for r in claimed] == [failed]
    store.record_generation("driver", generation(failed, 2), 30)
    store.finish_run("driver", failed)
    assert store.run(failed).status == "finished" and store.run(failed).error is None


def test_requeue_interrupted_runs_only_when_asked(store: SqlStore) -> None:
    exp = store.create_experiment(new_experiment("stopped", runs=3))
    stopped, dead, stale = (r.id for r in store.runs(exp.id))
    store.claim_runs("gone", limit=1, lease_seconds=600, experiment_id=exp.id)
    store.release_runs("gone", [stopped], "interrupted")
    # Still "running" in the database, but not held by a live driver: one whose holder is
    # known to be dead, one whose lease expired.
    store.claim_runs("dead-driver", limit=1, lease_seconds=600, experiment_id=exp.id)
    (last,) = store.claim_runs("hung", limit=1, lease_seconds=0.05, experiment_id=exp.id)
    assert last.lease_expires_at is not None
    expires = last.lease_expires_at
    wait_until(lambda: store.clock() > expires, "the lease to expire")

    with pytest.raises(InputError, match=f"run {dead} is held by a live driver"):
        store.requeue_runs(exp.id, ("failed", "interrupted"))
    assert store.requeue_runs(exp.id, dead_holders=["dead-driver"]) == []
    requeued = store.requeue_runs(exp.id, ("failed", "interrupted"), dead_holders=["dead-driver"])
    assert sorted(r.id for r in requeued) == [stopped, dead, stale]
    assert all(r.status == "queued" and r.lease_owner is None for r in requeued)
    with pytest.raises(ValueError):
        store.requeue_runs(exp.id, ("finished",))
