"""A database this user may not write can be read (issue 10, item 12).

Another user's results: the SQLite file mode 444 in a folder mode 555. The reading commands
(``status``, ``show``, ``export``, ``db check``) and the analysis API read it; when SQLite cannot
keep the WAL index there (no ``-shm`` and a folder it cannot create one in) they read the file
as immutable and say once, on one line, that the data may be stale - and, when its ``-wal``
holds commits, that those are not read. The commands that write give one line naming the file
(exit status 1). All run as the real console script; as root (whom permissions do not stop)
they run as the user ``nobody``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import pytest
import sqlalchemy as sa

from evoplat.errors import StoreError
from evoplat.store import open_store

from conftest import write_job
from console_script import Outcome, assert_one_error_line, everything, run_all
from sample_jobs import tiny_job
from unprivileged import other_user

JOB = tiny_job()

LATER_JOB = JOB.replace('name = "tiny"', 'name = "later"')

ANALYSIS = (
    "import sys, evoplat.analysis as ea; "
    "print(len(ea.runs_frame(sys.argv[1], 'tiny')), len(ea.generations_frame(sys.argv[1], 'tiny')))"
)


def status_json(out: Outcome) -> list[dict[str, object]]:
    assert out.code == 0, out.stderr
    runs: list[dict[str, object]] = json.loads(out.stdout)
    return runs


def digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()}


KINDS = {
    # (files copied, mode of the folder, opened immutable, what the note must also say)
    "clean": ((".db",), 0o555, True, "what is shown may be stale"),
    "wal": ((".db", ".db-wal"), 0o555, True, "-wal file holds"),
    "wal-and-shm": ((".db", ".db-wal", ".db-shm"), 0o555, False, ""),
    "file-only": ((".db",), 0o777, False, ""),
}


@pytest.fixture(scope="module")
def copies() -> Iterator[dict[str, object]]:
    """Read-only copies of one database, each in a folder of its own (see :data:`KINDS`), a
    writable scratch folder for the other user, and what ``status --json`` shows of the
    database before and after an experiment ("later") was submitted."""
    base = Path(tempfile.mkdtemp(prefix="evoplat-read-only-"))
    base.chmod(0o755)  # pytest's tmp_path is private to this user
    try:
        source = base / "source"
        source.mkdir()
        db = source / "runs.db"
        job = write_job(source, JOB, "tiny.toml")
        later = write_job(source, LATER_JOB, "later.toml")
        (ran,) = run_all([["run", str(job), "--inline", "-q", "--db", str(db)]], source)
        assert ran.code == 0, ran.stderr
        (before,) = run_all([["status", "--json", "--db", str(db)]], source)
        assert not db.with_name("runs.db-wal").exists()

        def copy(kind: str) -> None:
            files, mode, _, _ = KINDS[kind]
            folder = base / kind
            folder.mkdir()
            for suffix in files:
                target = folder / f"runs{suffix}"
                shutil.copyfile(source / f"runs{suffix}", target)
                target.chmod(0o444)
            folder.chmod(mode)

        # A reader that holds its snapshot keeps the submission from being checkpointed into
        # the file: it stays in the -wal, as while a run is writing.
        with closing(sqlite3.connect(db, isolation_level=None)) as holder:
            holder.execute("BEGIN")
            holder.execute("SELECT count(*) FROM runs").fetchall()
            (submitted,) = run_all([["submit", str(later), "--db", str(db)]], source)
            assert submitted.code == 0, submitted.stderr
            assert (source / "runs.db-wal").stat().st_size > 0
            copy("wal")
            copy("wal-and-shm")
            holder.execute("ROLLBACK")
        assert not db.with_name("runs.db-wal").exists()
        (after,) = run_all([["status", "--json", "--db", str(db)]], source)
        copy("clean")
        copy("file-only")
        scratch = base / "scratch"
        scratch.mkdir()
        scratch.chmod(0o777)
        yield {
            "base": base,
            "scratch": scratch,
            "before": status_json(before),
            "after": status_json(after),
        }
    finally:
        for path in [base, *base.rglob("*")]:
            if path.is_dir() and not path.is_symlink():
                path.chmod(stat.S_IRWXU)
        shutil.rmtree(base, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(KINDS))
def test_a_database_this_user_may_not_write_can_be_read(
    copies: dict[str, object], kind: str
) -> None:
    prefix = other_user()
    _, _, immutable, says = KINDS[kind]
    base, scratch = Path(str(copies["base"])), Path(str(copies["scratch"]))
    folder = base / kind
    db = str(folder / "runs.db")
    files_before, bytes_before = everything(folder), digest(folder)
    out = scratch / f"export-{kind}"
    commands = [
        ["status", "--json", "--db", db],
        ["show", "1", "--json", "--db", db],
        ["export", "tiny", "--out", str(out), "--format", "csv", "--db", db],
        ["db", "check", "--db", db],
    ]
    # No progress lines: an export slower than their interval (a loaded machine) would print
    # some, and stderr must hold only the read-only note.
    env = {"HOME": str(scratch), "EVOPLAT_PROGRESS_SECONDS": "86400"}
    outcomes = run_all(commands, scratch, env=env, prefix=prefix)
    analysis = subprocess.run(
        [*prefix, sys.executable, "-c", ANALYSIS, db],
        cwd=scratch,
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=600,
    )
    outcomes.append(Outcome(analysis.returncode, analysis.stdout, analysis.stderr))
    for result in outcomes:
        assert result.code == 0, result.stderr
        notes = result.stderr.splitlines()
        if immutable:
            # Once per process, on one line, whatever the process opened.
            assert len(notes) == 1, result.stderr
            assert "read as an immutable file" in notes[0] and "may be stale" in notes[0]
            assert db in notes[0] and says in notes[0], notes[0]
        else:
            assert notes == [], result.stderr
    # A copy whose -wal cannot be read shows the database as it was before those commits.
    expected = copies["before"] if kind == "wal" else copies["after"]
    assert status_json(outcomes[0]) == expected
    shown = json.loads(outcomes[1].stdout)
    assert (shown["run_id"], shown["experiment"], shown["status"]) == (1, "tiny", "finished")
    assert (out / "runs.csv").exists() and (out / "genomes.csv").exists()
    assert "up to date" in outcomes[3].stdout
    assert outcomes[4].stdout.split() == ["2", "6"]
    # Nothing was written next to the database.
    if kind != "file-only":  # (there SQLite may keep its -shm in the writable folder)
        assert everything(folder) == files_before
    assert {name: h for name, h in digest(folder).items() if name in bytes_before} == bytes_before


@pytest.mark.slow
def test_the_commands_that_write_say_the_database_is_read_only(
    copies: dict[str, object],
) -> None:
    prefix = other_user()
    base, scratch = Path(str(copies["base"])), Path(str(copies["scratch"]))
    job = write_job(scratch, JOB, "tiny-writer.toml")
    for kind in ("clean", "file-only"):
        folder = base / kind
        db = str(folder / "runs.db")
        files_before, bytes_before = everything(folder), digest(folder)
        commands = [
            ["run", str(job), "--inline", "-q", "--db", db],
            ["submit", str(job), "--db", db],
            ["work", "--inline", "-q", "--db", db],
            ["resume", "--inline", "-q", "--db", db],
            ["db", "upgrade", "--db", db],
        ]
        env = {"HOME": str(scratch)}
        for result in run_all(commands, scratch, env=env, prefix=prefix):
            assert_one_error_line(result, 1, f"database {db} is read-only for this user")
        if kind == "clean":
            assert everything(folder) == files_before
        assert {n: h for n, h in digest(folder).items() if n in bytes_before} == bytes_before


def test_a_read_only_store_never_writes(db_url: str, tmp_path: Path) -> None:
    """In process, on SQLite (a writable file: ``query_only``) and Postgres (read-only
    sessions): a write through a read-only store is refused and changes nothing."""
    writer = open_store(db_url)
    writer.close()
    store = open_store(db_url, read_only=True)
    try:
        assert store.experiments() == []
        with pytest.raises((StoreError, sa.exc.DBAPIError), match=r"read-?only"):
            store.release_runs("someone", [1], "queued")
    finally:
        store.close()
    if db_url.startswith("sqlite"):
        folder = Path(sa.engine.make_url(db_url).database or "").parent
        assert everything(folder) == ["runs.db"]  # a reader leaves no -wal or -shm behind
