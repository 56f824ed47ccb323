"""Exact resume at any moment: a real `evoplat run` killed with SIGKILL at 23 points of a
sweep - 14 inside a generation's write on SQLite and 3 on Postgres (after the generation's
statements, before their commit), 6 at moments chosen by the clock (in a longer sweep) - then
resumed with `evoplat resume`. Every time, nothing is half-written after the kill, and the
final database equals the uninterrupted run's."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from evoplat._faults import VARIABLE
from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results, query, recorded

pytestmark = [pytest.mark.slow, pytest.mark.crash]

JOB = """
[experiment]
name = "points"
seed = 11
generations = 150

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 20
p_cc = 0.5

[sweep]
"family.p_morphology" = [0.0, 0.2]
"""
WRITES = 2 * 151  # one generation write per generation per run

# Writes spread over the sweep, the first and the last included.
IN_WRITE = [1, 2, 17, 50, 77, 120, 151, 152, 180, 213, 250, 277, 301, 302]
IN_WRITE_POSTGRES = [1, 151, 302]
# By the clock, a longer sweep (a generation takes about a millisecond here, so the short one
# could end between a look at the database and the signal), killed once the share of its
# writes below is recorded; the last leaves hundreds of writes to go.
CLOCK_JOB = JOB.replace("generations = 150", "generations = 1500")
CLOCK_WRITES = 2 * 1501
BY_CLOCK = [0.05, 0.35, 0.65, 0.8]


def uninterrupted(folder: Path, job: str) -> str:
    url = f"sqlite:///{folder / 'reference.db'}"
    store = open_store(url)
    exp, _ = submit(store, load_job(write_job(folder, job)))
    Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    store.close()
    return url


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> str:
    return uninterrupted(tmp_path_factory.mktemp("points-reference"), JOB)


@pytest.fixture(scope="module")
def clock_reference(tmp_path_factory: pytest.TempPathFactory) -> str:
    return uninterrupted(tmp_path_factory.mktemp("clock-reference"), CLOCK_JOB)


def count_generations(url: str) -> int:
    return int(query(url, "SELECT count(*) FROM generations")[0][0])


def assert_nothing_half_written(url: str) -> None:
    """Every recorded generation is whole: contiguous from 0 with its genomes, and the run's
    generation and checkpoint are its last."""
    store = open_store(url, initialize=False)

    def q(sql: str) -> list[tuple[Any, ...]]:
        return query(url, sql)

    try:
        for run_id, generation in q("SELECT id, generation FROM runs"):
            gens = [
                g
                for (g,) in q(
                    f"SELECT generation FROM generations WHERE run_id = {int(run_id)} "
                    "ORDER BY generation"
                )
            ]
            assert gens == list(range(len(gens)))
            assert generation == (gens[-1] if gens else None)
            cp = q(f"SELECT generation FROM checkpoints WHERE run_id = {int(run_id)}")
            assert (cp[0][0] if cp else None) == generation
            (missing,) = q(
                "SELECT count(*) FROM population p LEFT JOIN genomes g "
                "ON g.run_id = p.run_id AND g.genome_id = p.genome_id "
                f"WHERE p.run_id = {int(run_id)} AND g.genome_id IS NULL"
            )[0]
            assert missing == 0
            (born,) = q(f"SELECT max(birth_generation) FROM genomes WHERE run_id = {int(run_id)}")[
                0
            ]
            assert born == generation
    finally:
        store.close()


def killed_in_write(job: Path, url: str, evoplat_bin: str, write: int) -> None:
    env = {**os.environ, VARIABLE: f"record:{write}"}
    run = subprocess.run(
        [evoplat_bin, "run", str(job), "--db", url, "--inline", "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert run.returncode == -signal.SIGKILL, run.stderr
    # The write that was under way is not there; all before it are.
    assert count_generations(url) == write - 1
    assert_nothing_half_written(url)


def resume(url: str, evoplat_bin: str) -> None:
    done = subprocess.run(
        [evoplat_bin, "resume", "--db", url, "--inline", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("write", IN_WRITE)
def test_killed_inside_a_generation_write(
    reference: str, tmp_path: Path, evoplat_bin: str, write: int
) -> None:
    url = f"sqlite:///{tmp_path / 'crash.db'}"
    killed_in_write(write_job(tmp_path, JOB), url, evoplat_bin, write)
    resume(url, evoplat_bin)
    assert count_generations(url) == WRITES
    assert_same_results(reference, url)


@pytest.mark.parametrize("write", IN_WRITE_POSTGRES)
def test_killed_inside_a_generation_write_on_postgres(
    reference: str, tmp_path: Path, evoplat_bin: str, postgres_url: str, write: int
) -> None:
    killed_in_write(write_job(tmp_path, JOB), postgres_url, evoplat_bin, write)
    resume(postgres_url, evoplat_bin)
    assert count_generations(postgres_url) == WRITES
    assert_same_results(reference, postgres_url)


@pytest.mark.parametrize("fraction", BY_CLOCK)
def test_killed_at_a_moment_chosen_by_the_clock(
    clock_reference: str, tmp_path: Path, evoplat_bin: str, fraction: float
) -> None:
    job = write_job(tmp_path, CLOCK_JOB)
    db = tmp_path / "crash.db"
    proc = subprocess.Popen(
        [evoplat_bin, "run", str(job), "--db", str(db), "--inline", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    while recorded(db) < fraction * CLOCK_WRITES:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 0 < recorded(db) < CLOCK_WRITES
    url = f"sqlite:///{db}"
    assert_nothing_half_written(url)
    resume(url, evoplat_bin)
    assert_same_results(clock_reference, url)
