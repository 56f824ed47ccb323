"""``StoreReader.row_count``: how many rows ``rows`` gives, counted by the database (the
progress of ``evoplat export`` shows rows written of these), on SQLite and Postgres."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from evoplat.store import open_store

from conftest import write_job
from sample_jobs import tiny_job

SCAFFOLDING_JOB = """
[experiment]
name = "lineages"
seed = 5
generations = 2

[family]
name = "assembly"
steps = 20

[algorithm]
name = "scaffolding-lineages"
population = 4
new_lineage_every = 1
turning = "smooth"
"""

COUNTED = ("generations", "genomes", "population", "fronts", "lineages", "failures")


def evoplat() -> str:
    path = shutil.which("evoplat", path=str(Path(sys.executable).parent))
    assert path, "the evoplat console script is not installed in this environment"
    return path


@pytest.mark.slow
def test_row_count_is_the_number_of_rows(db_url: str, tmp_path: Path) -> None:
    for job in (write_job(tmp_path, tiny_job(population=8)), write_job(tmp_path, SCAFFOLDING_JOB)):
        done = subprocess.run(
            [evoplat(), "run", str(job), "--db", db_url, "--inline", "-q"],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
    store = open_store(db_url, read_only=True)
    try:
        with store.snapshot() as reader:
            runs = [r.id for r in reader.runs()]
            for table in COUNTED:
                for ids in (runs, runs[:1], runs[1:], [], [*runs, 10**6, -1]):
                    assert reader.row_count(table, ids) == len(list(reader.rows(table, ids)))
                assert store.row_count(table, runs) == reader.row_count(table, runs)
            assert reader.row_count("lineages", runs) > 0 and reader.row_count("fronts", runs) > 0
            with pytest.raises(ValueError, match="unknown table"):
                reader.row_count("runs", runs)
    finally:
        store.close()
