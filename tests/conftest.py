"""Shared fixtures: databases (SQLite and Postgres), a small local Ray, job files."""

from __future__ import annotations

import os
import secrets
import shutil
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("EVOPLAT_SHARED") or ROOT.parent / "shared")
"""The project's shared folder (specs, the original servers' logs): beside the checkout, as CI
lays it out, or wherever ``EVOPLAT_SHARED`` says."""
POSTGRES_ENV = "EVOPLAT_TEST_POSTGRES_URL"


def postgres_base_url() -> str | None:
    return os.environ.get(POSTGRES_ENV) or None


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'runs.db'}"


@pytest.fixture
def postgres_url() -> Iterator[str]:
    """A fresh schema on the test Postgres server, dropped afterwards."""
    base = postgres_base_url()
    if base is None:
        pytest.skip(f"{POSTGRES_ENV} is not set")
    import sqlalchemy as sa

    schema = f"t_{secrets.token_hex(6)}"
    engine = sa.create_engine(base)
    with engine.begin() as conn:
        conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    sep = "&" if "?" in base else "?"
    try:
        yield f"{base}{sep}options=-csearch_path%3D{schema}"
    finally:
        with engine.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        engine.dispose()


@pytest.fixture(params=["sqlite", "postgres"])
def db_url(request: pytest.FixtureRequest) -> str:
    """Each test using it runs on SQLite and on Postgres."""
    if request.param == "sqlite":
        return str(request.getfixturevalue("sqlite_url"))
    return str(request.getfixturevalue("postgres_url"))


@pytest.fixture(scope="session", autouse=True)
def _one_undisturbed_run_per_job(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[None]:
    """dbdump.undisturbed runs each job once per test run. Under pytest-xdist each process's
    temporary folder is one folder of the run's (``.../pytest-N/popen-gw0``), so the run's own
    folder is its parent; without xdist it is the session's own (its parent holds earlier
    runs, whose references the code may no longer give)."""
    import dbdump

    base = tmp_path_factory.getbasetemp()
    run = base.parent if hasattr(request.config, "workerinput") else base
    dbdump.keep_references_in(run / "undisturbed")
    try:
        yield None
    finally:
        dbdump.keep_references_in(None)


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[None]:
    """One small local Ray for the whole session (2 workers). Its workers find the test
    stand-in families (``counting`` and ``scaffolded`` of tests/stubs.py) by the entry points
    of tests/evoplat_test_stubs-0.dist-info, since tests/ is on their path.

    Only Ray's processes get that path: the raylet, which starts the workers with its own
    environment, copies this process's when the executor starts Ray, and the variable is put
    back as it was as soon as Ray is up, so later tests (and the processes they start) see the
    environment they were given.
    """
    from evoplat.execution import ray_executor

    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(
            "PYTHONPATH",
            os.pathsep.join([str(ROOT / "tests"), *filter(None, [os.environ.get("PYTHONPATH")])]),
        )
        executor = ray_executor(num_cpus=2)
    try:
        yield None
    finally:
        executor.close()


def write_job(directory: Path, body: str, name: str = "job.toml") -> Path:
    path = directory / name
    path.write_text(textwrap.dedent(body).lstrip(), encoding="utf-8")
    return path


SMALL_JOB = """
[experiment]
name = "small"
seed = 7
replicates = 2
generations = 12

[family]
name = "arrowbot"
segments = 3
p_morphology = 0.2

[algorithm]
name = "stochastic-pareto"
population = 12
p_cc = 1.0

[sweep]
"family.p_morphology" = [0.0, 0.2]
"""


@pytest.fixture
def small_job(tmp_path: Path) -> Path:
    return write_job(tmp_path, SMALL_JOB)


@pytest.fixture
def evoplat_bin() -> str:
    path = shutil.which("evoplat", path=str(Path(os.sys.executable).parent))
    assert path, "the evoplat console script is not installed in this environment"
    return path
