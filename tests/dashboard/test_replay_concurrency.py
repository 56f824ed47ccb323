"""Replays on request, several at once: each answer is the right page or a one-line 503, never
a 500 nor a false "does not reproduce"; the dashboard bounds how many replay at a time, keeps
the pages it made, and leaves long simulations to ``evoplat replay``."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pytest

from evoplat.analysis import genome_lineage, replay_page
from evoplat.dashboard._replays import Replays
from evoplat.jobs import ResolvedRun
from evoplat.records import GenomeRecord, RunRecord
from evoplat.store import open_store

from conftest import write_job
from console_script import cli
from sample_jobs import assembly_job
from served import serve, stop
from waiting import wait_until

JOB = assembly_job("replays", generations=2)

STEPS = 200
"""Control steps of the job's simulations: long enough that replays started together overlap."""
EQUAL = "The replay reproduces the recorded metrics exactly."
CONCURRENT = 6


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> str:
    """An assembly run (run 1) recorded inline."""
    folder = tmp_path_factory.mktemp("replays")
    url = f"sqlite:///{folder / 'runs.db'}"
    job = write_job(folder, JOB)
    code, _, err = cli(
        "run", str(job), "--db", url, "--inline", "-q", "--set", f"family.steps={STEPS}"
    )
    assert code == 0, err
    return url


@pytest.fixture(scope="module")
def recorded(database: str) -> tuple[RunRecord, list[tuple[GenomeRecord, Any]]]:
    """Run 1 and its first genomes, each with its lineage."""
    store = open_store(database, read_only=True)
    try:
        with store.snapshot() as reader:
            run = reader.run(1)
            records = reader.genomes(1, list(range(CONCURRENT)))
            genomes = [(r, genome_lineage(reader, 1, r.lineage_id)) for r in records]
    finally:
        store.close()
    assert len(genomes) == CONCURRENT
    return run, genomes


def test_simulations_in_threads_give_what_each_gives_alone(
    recorded: tuple[RunRecord, list[tuple[GenomeRecord, Any]]],
) -> None:
    """The process's PyBullet clients are shared: two threads simulating at once must not
    reset each other's world."""
    from evoplat_workers.assembly._simulate import simulate_trace

    run, genomes = recorded
    resolved = ResolvedRun.of(run)
    params = resolved.family_params
    controllers = [resolved.family.decode(r.data, params) for r, _ in genomes[:3]]
    options = resolved.family.sim_options(params)
    alone = [simulate_trace(c, options) for c in controllers]
    start = threading.Barrier(len(controllers))

    def together(controller: Any) -> dict[str, np.ndarray]:
        start.wait()
        return simulate_trace(controller, options)

    with ThreadPoolExecutor(len(controllers)) as pool:
        at_once = list(pool.map(together, controllers))
    for one, other in zip(alone, at_once, strict=True):
        assert one.keys() == other.keys()
        for key in one:
            assert np.array_equal(one[key], other[key], equal_nan=True), key


def test_concurrent_replays_are_right_or_busy(database: str, evoplat_bin: str) -> None:
    """Replays of different genomes asked for at the same moment, over HTTP."""
    served = serve(evoplat_bin, "--db", database)
    try:
        start = threading.Barrier(CONCURRENT)

        def ask(genome_id: int) -> tuple[int, str]:
            start.wait()
            return served.get(f"/runs/1/genomes/{genome_id}/replay")

        with ThreadPoolExecutor(CONCURRENT) as pool:
            answers = list(pool.map(ask, range(CONCURRENT)))
        statuses = sorted(status for status, _ in answers)
        for status, body in answers:
            if status == 200:
                assert EQUAL in body, body[:500]
                assert "does not reproduce" not in body
            else:
                assert status == 503, body[:500]
                assert body.startswith("503: ") and body.count("\n") == 1, body
        assert statuses.count(200) >= 1, statuses
        # Asked again one at a time, every genome replays, and reproduces.
        for genome_id in range(CONCURRENT):
            status, body = served.get(f"/runs/1/genomes/{genome_id}/replay")
            assert status == 200 and EQUAL in body, (genome_id, status, body[:300])
    finally:
        stop(served)


@pytest.fixture
def blocked() -> Iterator[tuple[threading.Event, threading.Event]]:
    """(entered, release): a replay's simulation sets ``entered`` and waits for ``release``."""
    entered, release = threading.Event(), threading.Event()
    yield entered, release
    release.set()


def test_a_busy_dashboard_answers_503_and_keeps_what_it_replayed(
    recorded: tuple[RunRecord, list[tuple[GenomeRecord, Any]]],
    blocked: tuple[threading.Event, threading.Event],
) -> None:
    run, genomes = recorded
    (first, first_lineage), (second, second_lineage) = genomes[:2]
    entered, release = blocked
    replays = Replays(at_once=1)
    made: list[int] = []

    def slow() -> str | None:
        made.append(first.genome_id)
        entered.set()
        release.wait()
        return replay_page(run, first, first_lineage, "")

    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(replays.answer, run, first, first_lineage, slow)
        wait_until(entered.is_set, "the first replay to simulate")
        busy = replays.answer(run, second, second_lineage, lambda: pytest.fail("ran"))
        assert busy.status_code == 503
        body = bytes(busy.body).decode()
        assert body.startswith("503: ") and body.count("\n") == 1
        assert f"evoplat replay {second.genome_id} --run {run.id}" in body
        release.set()
        done = pending.result()
    assert done.status_code == 200 and EQUAL in bytes(done.body).decode()
    # Asked again, the page comes from the cache: nothing is simulated, even when busy.
    again = replays.answer(run, first, first_lineage, lambda: pytest.fail("simulated again"))
    assert again.status_code == 200 and again.body == done.body
    assert made == [first.genome_id]


def test_a_long_simulation_is_left_to_the_command(
    recorded: tuple[RunRecord, list[tuple[GenomeRecord, Any]]],
) -> None:
    run, genomes = recorded
    record, lineage = genomes[0]
    replays = Replays(most_steps=STEPS)  # the job's STEPS x 2 substeps is more
    answer = replays.answer(run, record, lineage, lambda: pytest.fail("simulated"))
    body = bytes(answer.body).decode()
    assert answer.status_code == 422 and body.count("\n") == 1, body
    assert f"{STEPS * 2} physics steps" in body
    assert f"evoplat replay {record.genome_id} --run {run.id}" in body
