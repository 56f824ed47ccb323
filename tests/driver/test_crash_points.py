"""Exact resume at any moment: a real `evoplat run` killed with SIGKILL inside a generation's
write (after its statements, before their commit) - at every boundary of the sweep's writes
and at a fixed sample of the writes between them, on SQLite, and at three of them on Postgres -
and at 4 moments chosen by the clock (in a longer sweep), then resumed with `evoplat resume`.
Every time, nothing is half-written after the kill, and the final database equals the
undisturbed run's."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest

from evoplat._faults import VARIABLE
from evoplat.store import open_store

from conftest import write_job
from dbdump import assert_same_results, query, recorded, undisturbed
from waiting import wait_until

pytestmark = [pytest.mark.slow, pytest.mark.crash]

SWEEP = """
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
# Each run in two segment tasks whatever the machine's speed: the first is one generation (its
# cost not yet measured), the second the rest of the run (the largest task_seconds), so the
# writes come in the order ORDER says.
JOB = f"""{SWEEP}
[execution]
unit = "segment"
task_seconds = 3600
"""
GENERATIONS = 151
WRITES = 2 * GENERATIONS  # one generation write per generation per run
# The inline driver's writes, (grid point, generation) in order: it records a segment's
# generations after sending (here: computing) the run's next segment, so both runs' generation
# 0 come first, then the whole of the first run, then the whole of the second.
ORDER = [(0, 0), (1, 0)] + [(point, g) for point in (0, 1) for g in range(1, GENERATIONS)]
assert len(ORDER) == WRITES

# Every boundary: the first write (nothing recorded yet), the second run's first, each run's
# second segment's first (a run with only generation 0 recorded; for the second run, the
# first run finished), each run's last (the run complete but for one generation), the last.
BOUNDARIES = [1, 2, 3, 152, 153, 302]
# Interior writes, fixed: one early and one late inside each run's long segment.
INTERIOR = [40, 120, 190, 270]
IN_WRITE = sorted(BOUNDARIES + INTERIOR)
IN_WRITE_POSTGRES = [1, 152, 302]
# By the clock, a longer sweep (a generation takes about a millisecond here, so the short one
# could end between a look at the database and the signal), killed once the share of its
# writes below is recorded; the last leaves hundreds of writes to go.
CLOCK_JOB = SWEEP.replace("generations = 150", "generations = 1500")
CLOCK_WRITES = 2 * 1501
BY_CLOCK = [0.05, 0.35, 0.65, 0.8]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> str:
    folder = tmp_path_factory.mktemp("points-reference")
    return undisturbed(folder, write_job(folder, JOB))


@pytest.fixture(scope="module")
def clock_reference(tmp_path_factory: pytest.TempPathFactory) -> str:
    folder = tmp_path_factory.mktemp("clock-reference")
    return undisturbed(folder, write_job(folder, CLOCK_JOB))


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
    # The write that was under way is not there; all before it are (so the kill was where
    # ORDER says: a boundary is the boundary it is named as).
    written = query(
        url,
        "SELECT r.point_index, g.generation FROM generations g JOIN runs r ON r.id = g.run_id",
    )
    assert sorted(written) == sorted(ORDER[: write - 1]), "the writes came in another order"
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
    log = tmp_path / "run.log"
    with log.open("wb") as err:
        proc = subprocess.Popen(
            [evoplat_bin, "run", str(job), "--db", str(db), "--inline", "--quiet"],
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
    wait_until(
        lambda: recorded(db) >= fraction * CLOCK_WRITES,
        f"{fraction:.0%} of the writes recorded",
        processes=[proc],
        log=log,
        interval=0.005,
    )
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 0 < recorded(db) < CLOCK_WRITES
    url = f"sqlite:///{db}"
    assert_nothing_half_written(url)
    resume(url, evoplat_bin)
    assert_same_results(clock_reference, url)
