"""The store contract, on SQLite and on Postgres (the same tests for both)."""

from __future__ import annotations

import threading
import time

import pytest
import sqlalchemy as sa

from evoplat.errors import InputError, LeaseLostError, NotFoundError, StoreError
from evoplat.records import (
    FailureRecord,
    GenerationRecord,
    GenomeRecord,
    NewExperiment,
    NewRun,
)
from evoplat.store import SqlStore, open_store

from dbdump import query
from sample_jobs import run_params

PARAMS = run_params()


def new_experiment(name: str = "exp", runs: int = 3) -> NewExperiment:
    return NewExperiment(
        name=name,
        spec={"document": {"experiment": {"name": name}}},
        job_file="job.toml",
        code_version="test",
        seed=1,
        runs=tuple(NewRun(i // 2, i % 2, 100 + i, PARAMS, {"family.x": i}) for i in range(runs)),
    )


def genome(gid: int, parent: int | None = None, gen: int = 0) -> GenomeRecord:
    return GenomeRecord(
        genome_id=gid,
        local_id=gid,
        parent_id=parent,
        lineage_id=gid if parent is None else 0,
        birth_generation=gen,
        operator="init-dense" if parent is None else "controller-insert",
        data=bytes([2, gid % 3, 1, 0, 2, 1, 1, 0, 2, 1, 1]),
        metrics={"error": -1.0 / (gid + 1), "connections": float(gid), "odd": float("inf")},
    )


def generation(
    run_id: int, g: int, new: list[GenomeRecord], population: list[int], front: list[int]
) -> GenerationRecord:
    return GenerationRecord.of(
        run_id=run_id,
        generation=g,
        genomes=tuple(new),
        population=tuple(population),
        front=tuple(front),
        best_genome_id=population[-1],
        summary={"best_error": -0.5, "mu_l1": 1.0},
        checkpoint={"generation": g + 1, "front": front, "rng": {"kind": "x", "n": 2**100}},
    )


@pytest.fixture
def store(db_url: str) -> SqlStore:
    s = open_store(db_url)
    yield s
    s.close()


def test_create_and_read_experiment(store: SqlStore) -> None:
    exp = store.create_experiment(new_experiment())
    assert exp.name == "exp"
    assert exp.run_counts == {"queued": 3}
    assert store.experiment("exp").id == exp.id
    assert store.experiment(exp.id).name == "exp"
    assert store.experiment(str(exp.id)).name == "exp"
    runs = store.runs(exp.id)
    assert [r.seed for r in runs] == [100, 101, 102]
    assert runs[0].params == PARAMS
    assert runs[2].point == {"family.x": 2}
    assert all(r.status == "queued" and r.generation is None for r in runs)
    with pytest.raises(NotFoundError):
        store.experiment("nope")
    with pytest.raises(NotFoundError):
        store.run(10_000)


def test_duplicate_name_is_an_input_error(store: SqlStore) -> None:
    store.create_experiment(new_experiment())
    with pytest.raises(InputError, match="already exists"):
        store.create_experiment(new_experiment())
    assert len(store.experiments()) == 1


def test_generation_round_trip_and_ancestry(store: SqlStore) -> None:
    exp = store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=5, lease_seconds=30)
    assert run.status == "running" and run.lease_owner == "me"
    store.record_generation(
        "me", generation(run.id, 0, [genome(0), genome(1), genome(2)], [2, 0, 1], [0, 1]), 30
    )
    store.record_generation(
        "me", generation(run.id, 1, [genome(3, 1, 1)], [2, 3, 0, 1], [3, 1]), 30
    )
    store.record_generation("me", generation(run.id, 2, [genome(4, 3, 2)], [4, 3, 1], [4]), 30)
    got = store.run(run.id)
    assert got.generation == 2 and got.summary == {"best_error": -0.5, "mu_l1": 1.0}
    cp = store.checkpoint(run.id)
    assert cp is not None and cp.generation == 2 and cp.state["rng"]["n"] == 2**100
    assert store.genomes(run.id, [4, 0]) == [genome(4, 3, 2), genome(0)]
    chain = store.ancestry(run.id, 4)
    assert [g.genome_id for g in chain] == [4, 3, 1]
    pop = list(store.rows("population", [run.id]))
    assert pop[:3] == [(run.id, 0, 0, 2, False), (run.id, 0, 1, 0, True), (run.id, 0, 2, 1, True)]
    fronts = list(store.rows("fronts", [run.id]))
    assert fronts[:2] == [(run.id, 0, 0, 1, 0), (run.id, 0, 1, 2, 1)]
    gens = list(store.rows("generations", [run.id]))
    assert [(g[1], g[2], g[3], g[4], g[5]) for g in gens] == [
        (0, 3, 2, 0, 1),
        (1, 4, 2, 1, 1),
        (2, 3, 1, 1, 1),
    ]
    genomes = list(store.rows("genomes", [run.id]))
    assert genomes[0][7] == genome(0).data
    assert '"odd":Infinity' in genomes[0][8]
    assert exp.id == got.experiment_id


def test_generations_must_follow_each_other(store: SqlStore) -> None:
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    with pytest.raises(LeaseLostError, match="does not follow"):
        store.record_generation("me", generation(run.id, 1, [genome(0)], [0], [0]), 30)
    store.record_generation("me", generation(run.id, 0, [genome(0)], [0], [0]), 30)
    with pytest.raises(LeaseLostError, match="does not follow"):
        store.record_generation("me", generation(run.id, 0, [genome(1)], [1], [1]), 30)
    assert [g.genome_id for g in store.genomes(run.id, [0])] == [0]
    assert len(list(store.rows("genomes", [run.id]))) == 1


def test_only_the_lease_holder_writes(store: SqlStore) -> None:
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    with pytest.raises(LeaseLostError, match="no longer held"):
        store.record_generation("other", generation(run.id, 0, [genome(0)], [0], [0]), 30)
    assert store.run(run.id).generation is None
    assert list(store.rows("genomes", [run.id])) == []


def test_a_failed_generation_write_leaves_nothing(store: SqlStore) -> None:
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    bad = generation(run.id, 0, [genome(0), genome(0)], [0], [0])  # duplicate genome id
    with pytest.raises(Exception):  # noqa: B017 - the database's integrity error
        store.record_generation("me", bad, 30)
    assert store.run(run.id).generation is None
    assert store.checkpoint(run.id) is None
    assert list(store.rows("population", [run.id])) == []


def test_claims_leases_and_takeover(store: SqlStore) -> None:
    exp = store.create_experiment(new_experiment(runs=3))
    first = store.claim_runs("a", limit=2, lease_seconds=0.2)
    assert [r.id for r in first] == [r.id for r in store.runs(exp.id)][:2]
    second = store.claim_runs("b", limit=5, lease_seconds=30)
    assert len(second) == 1
    assert store.claim_runs("c", limit=5, lease_seconds=30) == []
    assert store.renew_leases("b", [second[0].id], 30) == {second[0].id}
    assert store.renew_leases("c", [second[0].id], 30) == set()
    time.sleep(0.3)
    taken = store.claim_runs("c", limit=5, lease_seconds=30, expired=True)
    assert sorted(r.id for r in taken) == sorted(r.id for r in first)
    assert store.renew_leases("a", [r.id for r in first], 30) == set()
    dead = store.claim_runs("d", limit=5, lease_seconds=30, takeover=["b"])
    assert [r.id for r in dead] == [second[0].id]


def test_release_finish_fail(store: SqlStore) -> None:
    exp = store.create_experiment(new_experiment(runs=3))
    a, b, c = store.claim_runs("me", limit=3, lease_seconds=30)
    store.release_runs("me", [a.id], "interrupted")
    store.finish_run("me", b.id)
    store.fail_run("me", c.id, "boom")
    statuses = {r.id: (r.status, r.lease_owner, r.error) for r in store.runs(exp.id)}
    assert statuses == {
        a.id: ("interrupted", None, None),
        b.id: ("finished", None, None),
        c.id: ("failed", None, "boom"),
    }
    again = store.claim_runs("you", limit=5, lease_seconds=30, statuses=("interrupted",))
    assert [r.id for r in again] == [a.id]
    assert store.run_counts(exp.id) == {"running": 1, "finished": 1, "failed": 1}


def _claim_state(run: object) -> tuple[object, ...]:
    fields = ("status", "lease_owner", "lease_expires_at", "heartbeat_at", "started_at", "error")
    return tuple(getattr(run, f) for f in fields)


def test_an_undone_claim_leaves_the_run_as_it_was(store: SqlStore) -> None:
    exp = store.create_experiment(new_experiment(runs=2))
    first, second = store.claim_runs("a", limit=2, lease_seconds=0.01)
    store.fail_run("a", second.id, "boom")
    time.sleep(0.02)  # first's lease expires: "b" takes it over, then gives it back
    before = {r.id: _claim_state(r) for r in store.runs(exp.id)}
    claimed = store.claim_runs("b", limit=5, lease_seconds=30, statuses=("failed",), expired=True)
    assert sorted(r.id for r in claimed) == [first.id, second.id]
    assert all(_claim_state(r) != before[r.id] for r in claimed)
    for run in claimed:
        store.undo_claim("b", run)
    assert {r.id: _claim_state(r) for r in store.runs(exp.id)} == before
    # Only the claimant can undo its claim.
    (again,) = store.claim_runs("c", limit=1, lease_seconds=30, statuses=("failed",))
    store.undo_claim("b", claimed[1])
    assert store.run(again.id).lease_owner == "c"


def test_failures_are_recorded(store: SqlStore) -> None:
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    store.record_failures([FailureRecord(run.id, 3, 7, 1, "host:1", "ValueError: x")])
    rows = list(store.rows("failures", [run.id]))
    assert [r[:6] for r in rows] == [(run.id, 3, 7, 1, "host:1", "ValueError: x")]


def test_concurrent_claims_never_share_a_run(db_url: str) -> None:
    setup = open_store(db_url)
    setup.create_experiment(new_experiment(runs=40))
    setup.close()
    got: dict[str, list[int]] = {}

    def claimer(name: str) -> None:
        s = SqlStore(db_url)
        mine: list[int] = []
        while True:
            runs = s.claim_runs(name, limit=3, lease_seconds=30)
            if not runs:
                break
            mine.extend(r.id for r in runs)
        got[name] = mine
        s.close()

    threads = [threading.Thread(target=claimer, args=(f"d{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    claimed = [r for ids in got.values() for r in ids]
    assert len(claimed) == 40 and len(set(claimed)) == 40


def test_snapshot_reads_are_consistent(store: SqlStore) -> None:
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    store.record_generation("me", generation(run.id, 0, [genome(0)], [0], [0]), 30)
    with store.snapshot() as reader:
        before = list(reader.rows("generations", [run.id]))
        store.record_generation("me", generation(run.id, 1, [genome(1, 0, 1)], [1, 0], [1]), 30)
        after_in_snapshot = list(reader.rows("generations", [run.id]))
        assert reader.run(run.id).generation == 0
    assert before == after_in_snapshot
    assert len(list(store.rows("generations", [run.id]))) == 2


def test_population_and_fronts_views_match_the_reader(store: SqlStore, db_url: str) -> None:
    store_url = db_url
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    store.record_generation(
        "me", generation(run.id, 0, [genome(0), genome(1), genome(2)], [2, 0, 1], [0, 1]), 30
    )
    store.record_generation(
        "me", generation(run.id, 1, [genome(3, 1, 1)], [2, 3, 0, 1], [3, 1]), 30
    )
    population = query(
        store_url,
        f"SELECT run_id, generation, position, genome_id, in_front FROM population "
        f"WHERE run_id = {run.id} ORDER BY generation, position",
    )
    fronts = query(
        store_url,
        f"SELECT run_id, generation, position, population_position, genome_id FROM fronts "
        f"WHERE run_id = {run.id} ORDER BY generation, position",
    )
    assert [(*r[:4], bool(r[4])) for r in population] == list(store.rows("population", [run.id]))
    assert fronts == list(store.rows("fronts", [run.id]))
    assert fronts == [
        (run.id, 0, 0, 1, 0),
        (run.id, 0, 1, 2, 1),
        (run.id, 1, 0, 1, 3),
        (run.id, 1, 1, 3, 1),
    ]


def test_no_sqlalchemy_error_leaves_the_store(store: SqlStore, db_url: str) -> None:
    """A database that refuses a statement (here: a table dropped behind evoplat's back) gives
    the project's StoreError in one line, not SQLAlchemy's."""
    store.create_experiment(new_experiment(runs=1))
    (run,) = store.claim_runs("me", limit=1, lease_seconds=30)
    engine = sa.create_engine(db_url)
    with engine.begin() as conn:
        conn.execute(sa.text("DROP TABLE checkpoints"))
    engine.dispose()
    with pytest.raises(StoreError) as caught:
        store.checkpoint(run.id)
    assert not isinstance(caught.value, sa.exc.SQLAlchemyError)
    assert str(caught.value).startswith("database ") and "\n" not in str(caught.value)
