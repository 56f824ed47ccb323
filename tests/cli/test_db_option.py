"""A mistyped ``--db`` creates nothing (issue 10, item 11).

Only ``run`` and ``submit`` (and ``db upgrade``, which makes a schema) create a database. Every
other command, and the analysis API, given a SQLite file that does not exist says so in one line
naming the path and exits non-zero, and leaves the folder as it was: no database file, no
``-wal`` or ``-shm``. A SQLite path or URL with a query string (``x.db?mode=ro``, ``run?1.db``)
is refused in one line naming the forms evoplat takes - SQLAlchemy would otherwise take part of
the name for its options, warn about them, and create another file. The commands run as the
real console script, in subprocesses.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import evoplat.analysis as ea
from evoplat.errors import NotFoundError

from conftest import write_job
from console_script import assert_one_error_line, everything, run_all
from sample_jobs import TINY_JOB

pytestmark = pytest.mark.slow


NOT_CREATING = [
    ["resume", "--inline", "-q"],
    ["work", "--inline", "-q"],
    ["work", "--inline", "-q", "--experiment", "nope"],
    ["status"],
    ["status", "--json"],
    ["show", "1"],
    ["export", "tiny", "--out", "out"],
    ["replay", "1"],
]


def test_a_missing_database_is_one_line_and_creates_nothing(tmp_path: Path) -> None:
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    before = everything(tmp_path)
    commands = [[*args, "--db", "typo.db"] for args in NOT_CREATING]
    commands.append(["db", "check", "--db", "typo.db"])
    for args, out in zip(commands, run_all(commands, tmp_path), strict=True):
        code = 1 if args[:2] == ["db", "check"] else 2
        assert_one_error_line(out, code, "no database at typo.db", "creates one")
    # The same through $EVOPLAT_DB, and with neither: the default ./evoplat.db is not made.
    some = [["resume", "--inline", "-q"], ["work", "--inline", "-q"], ["status"]]
    env_outcomes = run_all(some, tmp_path, env={"EVOPLAT_DB": "sqlite:///typo.db"})
    default_outcomes = run_all(some, tmp_path)
    for out in env_outcomes:
        assert_one_error_line(out, 2, "no database at typo.db")
    for out in default_outcomes:
        assert_one_error_line(out, 2, "no database at evoplat.db")
    assert everything(tmp_path) == before
    assert job.exists()


def test_the_analysis_api_creates_no_database(tmp_path: Path) -> None:
    missing = tmp_path / "typo.db"
    for source in (str(missing), f"sqlite:///{missing}"):
        with pytest.raises(NotFoundError, match=f"no database at {missing}"):
            ea.runs_frame(source, "tiny")
    assert everything(tmp_path) == []


def test_run_submit_and_db_upgrade_still_create_a_database(tmp_path: Path) -> None:
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    commands = [
        ["submit", str(job), "--db", "a.db"],
        ["db", "upgrade", "--db", "b.db"],
        ["run", str(job), "--inline", "-q", "--db", "c.db"],
    ]
    for out in run_all(commands, tmp_path):
        assert out.code == 0, out.stderr
    assert everything(tmp_path) == ["a.db", "b.db", "c.db", "tiny.toml"]


QUERY_STRINGS = [
    ("x.db?mode=ro", "?mode=ro"),
    ("run?1.db", "?1.db"),
    ("sqlite:///x.db?mode=ro&uri=true", "?mode=ro&uri=true"),
    ("sqlite:///x.db?", "(?)"),
]


@pytest.mark.parametrize("db, query", QUERY_STRINGS, ids=[q[0] for q in QUERY_STRINGS])
def test_a_query_string_in_a_sqlite_path_is_one_line_and_creates_nothing(
    tmp_path: Path, db: str, query: str
) -> None:
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    before = everything(tmp_path)
    commands = [
        ["run", str(job), "--inline", "-q", "--db", db],
        ["submit", str(job), "--db", db],
        ["status", "--db", db],
        ["db", "upgrade", "--db", db],
    ]
    outcomes = run_all(commands, tmp_path)
    outcomes += run_all([["work", "--inline", "-q"]], tmp_path, env={"EVOPLAT_DB": db})
    for out in outcomes:
        line = assert_one_error_line(out, 2, "no query string", query, "sqlite:///FILE")
        assert "Warning" not in out.stderr, line
    assert everything(tmp_path) == before


def test_a_question_mark_in_a_file_name_is_percent_encoded(tmp_path: Path) -> None:
    """The file made is the one named, whole."""
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    (submitted,) = run_all([["submit", str(job), "--db", "sqlite:///a%3Fb.db"]], tmp_path)
    assert submitted.code == 0, submitted.stderr
    (status,) = run_all([["status", "--json", "--db", "sqlite:///a%3Fb.db"]], tmp_path)
    assert status.code == 0 and '"status": "queued"' in status.stdout, status.stderr
    assert everything(tmp_path) == ["a?b.db", "tiny.toml"]


def test_a_directory_is_not_a_database(tmp_path: Path) -> None:
    (tmp_path / "results").mkdir()
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    before = everything(tmp_path)
    commands = [["status", "--db", "results"], ["submit", str(job), "--db", "results"]]
    for out in run_all(commands, tmp_path):
        assert_one_error_line(out, 2, "results", "a directory, not a SQLite file")
    assert everything(tmp_path) == before
