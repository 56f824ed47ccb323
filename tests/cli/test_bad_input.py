"""Guarantee 7: bad input gets one clear line on stderr and changes nothing.

Every case runs the real command line - typer's runner in this process, for speed, and a
sample of them through the ``evoplat`` console script - and checks that:

- the exit status is the documented one (2: input you can correct; 1: a database or execution
  problem), never 0;
- stderr is exactly one line, ``error: ...``, that names what was wrong (the file, key, URL or
  address), and stdout is empty;
- no Python traceback escapes (in process: any exception but ``SystemExit`` fails the test);
- nothing was written: the working directory holds the same files (no database file, no export
  directory), and the database holds the same rows (a dump of every table before and after).

The cases: job files (malformed TOML, unknown tables, keys, families and algorithms, wrong
types, values out of range, empty or bad sweeps, contradicting parameters, unreadable files),
``--set`` overrides, command-line usage errors, unknown experiments and runs, databases at an
older or newer schema revision or not evoplat's, a corrupt genome blob, unusable, unsupported
and unreachable database URLs (loopback and non-loopback hosts), and Ray addresses that do not
answer - each for run, submit, work, resume, status, show, export and db check where it applies.
"""

from __future__ import annotations

import hashlib
import secrets
import shutil
import sqlite3
import tempfile
from collections.abc import Callable, Iterator
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from alembic import command

from evoplat.store._schema import alembic_config

from conftest import ROOT, postgres_base_url, write_job
from console_script import Outcome, assert_one_error_line, cli, run_all, tree
from sample_jobs import TINY_JOB

FRESH_JOB = TINY_JOB.replace('name = "tiny"', 'name = "fresh"')
"""A valid job that no database here holds yet: a command given it would have work to do."""

GARBAGE = b"\xde\xad\xbe\xef"


# -- running a command and checking what it did -----------------------------------------------


def db_state(url: str) -> Any:
    """Everything in the database, for before/after comparisons: a dump of every table (SQLite:
    the SQL dump; Postgres: every table's rows), the file's hash if SQLite cannot read it, or
    None if the SQLite file does not exist."""
    if url.startswith("sqlite"):
        path = Path(sa.engine.make_url(url).database or "")
        if not path.exists():
            return None
        try:
            with closing(sqlite3.connect(path)) as conn:
                return list(conn.iterdump())
        except sqlite3.DatabaseError:
            return hashlib.sha256(path.read_bytes()).hexdigest()
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            tables = sorted(sa.inspect(conn).get_table_names())
            return {
                t: sorted(repr(tuple(r)) for r in conn.execute(sa.text(f'SELECT * FROM "{t}"')))
                for t in tables
            }
    finally:
        engine.dispose()


@pytest.fixture
def unchanged(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[..., None]]:
    """Call ``unchanged(url, ...)`` just before the command: after the test, the working
    directory (``tmp_path``) and every database given must be as they were then."""
    monkeypatch.chdir(tmp_path)  # a command that fell back to ./evoplat.db would show here
    monkeypatch.delenv("EVOPLAT_DB", raising=False)
    watched: dict[str, Any] = {}
    files: list[list[str]] = []

    def watch(*urls: str) -> None:
        files.append(tree(tmp_path))
        for url in urls:
            watched[url] = db_state(url)

    yield watch
    assert files, "the test did not say what must stay unchanged"
    assert tree(tmp_path) == files[0], "files were created or removed"
    for url, before in watched.items():
        assert db_state(url) == before, f"{url} changed"


# -- databases ------------------------------------------------------------------------------


def _sqlite_url(path: Path) -> str:
    return f"sqlite:///{path}"


def populate(url: str, directory: Path) -> None:
    """Experiment "tiny" (runs 1-2: run 1 finished; run 2 interrupted at generation 2 of 4) and
    experiment "queued" (runs 3-4, queued): every command has something to do."""
    job = write_job(directory, TINY_JOB, "tiny.toml")
    out = cli("run", str(job), "--db", url, "--inline", "-q")
    assert out.code == 0, out.stderr
    out = cli("submit", str(job), "--db", url, "--name", "queued")
    assert out.code == 0, out.stderr
    engine = sa.create_engine(url)
    with engine.begin() as conn:
        params = conn.execute(sa.text("SELECT params FROM runs WHERE id = 2")).scalar_one()
        params = params.replace('"generations":2', '"generations":4')
        assert '"generations":4' in params
        conn.execute(
            sa.text(
                "UPDATE runs SET status = 'interrupted', generations = 4, params = :p, "
                "finished_at = NULL WHERE id = 2"
            ),
            {"p": params},
        )
    engine.dispose()


def best_genome(url: str, run_id: int) -> int:
    engine = sa.create_engine(url)
    with engine.connect() as conn:
        gid = conn.execute(
            sa.text(
                "SELECT best_genome_id FROM generations WHERE run_id = :r ORDER BY generation DESC"
            ),
            {"r": run_id},
        ).first()
    engine.dispose()
    assert gid is not None
    return int(gid[0])


def corrupt_best_genome(url: str, run_id: int = 2) -> int:
    """Overwrite the stored bytes of the run's last best genome (also a member of its last
    population, so resuming the run must decode it) with garbage, by raw SQL."""
    gid = best_genome(url, run_id)
    engine = sa.create_engine(url)
    with engine.begin() as conn:
        conn.execute(
            sa.text("UPDATE genomes SET data = :d WHERE run_id = :r AND genome_id = :g"),
            {"d": GARBAGE, "r": run_id, "g": gid},
        )
    engine.dispose()
    return gid


def set_revision(url: str, revision: str) -> None:
    engine = sa.create_engine(url)
    with engine.begin() as conn:
        conn.execute(sa.text("UPDATE alembic_version SET version_num = :v"), {"v": revision})
    engine.dispose()


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """SQLite files, made once; each test works on a copy."""
    base = tmp_path_factory.mktemp("templates")
    made = {"populated": base / "populated.db"}
    populate(_sqlite_url(made["populated"]), base)
    made["newer"] = base / "newer.db"
    shutil.copy(made["populated"], made["newer"])
    set_revision(_sqlite_url(made["newer"]), "9999")
    made["corrupt"] = base / "corrupt.db"
    shutil.copy(made["populated"], made["corrupt"])
    corrupt_best_genome(_sqlite_url(made["corrupt"]))
    made["old"] = ROOT / "tests" / "store" / "fixtures" / "rev0001.db"
    made["foreign"] = base / "foreign.db"
    with closing(sqlite3.connect(made["foreign"])) as conn:
        conn.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT)")
        conn.execute("INSERT INTO notes (text) VALUES ('not evoplat''s')")
        conn.commit()
    made["empty"] = base / "empty.db"
    made["empty"].write_bytes(b"")
    made["notdb"] = base / "notdb.db"
    made["notdb"].write_bytes(b"this is not a database\n" * 200)
    return made


def sqlite_db(templates: dict[str, Path], kind: str, directory: Path) -> str:
    """A copy of template ``kind`` in ``directory`` (``missing``: a file that does not exist;
    ``nodir``: a file in a directory that does not exist)."""
    if kind == "missing":
        return _sqlite_url(directory / "new.db")
    if kind == "nodir":
        return _sqlite_url(directory / "no-such-dir" / "new.db")
    path = directory / "runs.db"
    shutil.copy(templates[kind], path)
    return _sqlite_url(path)


@pytest.fixture(scope="module")
def pg_databases() -> Iterator[dict[str, str]]:
    """Postgres schemas, made once for the module: the commands must change nothing, and each
    test compares its own before and after."""
    base = postgres_base_url()
    if base is None:
        pytest.skip("EVOPLAT_TEST_POSTGRES_URL is not set")
    engine = sa.create_engine(base)
    made: dict[str, str] = {}
    sep = "&" if "?" in base else "?"

    def schema(kind: str) -> str:
        name = f"t_{secrets.token_hex(6)}"
        with engine.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{name}"'))
        made[kind] = f"{base}{sep}options=-csearch_path%3D{name}"
        return made[kind]

    try:
        with pytest.MonkeyPatch.context() as mp:
            directory = Path(tempfile.mkdtemp(prefix="evoplat-bad-input-"))
            mp.chdir(directory)
            for kind in ("populated", "newer", "corrupt"):
                populate(schema(kind), directory)
            set_revision(made["newer"], "9999")
            corrupt_best_genome(made["corrupt"])
            old = sa.create_engine(schema("old"))
            with old.begin() as conn:
                command.upgrade(alembic_config(conn), "0001")
            old.dispose()
            foreign = sa.create_engine(schema("foreign"))
            with foreign.begin() as conn:
                conn.execute(sa.text("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT)"))
            foreign.dispose()
            schema("empty")
            shutil.rmtree(directory, ignore_errors=True)
        yield made
    finally:
        with engine.begin() as conn:
            for url in made.values():
                name = url.rsplit("%3D", 1)[1]
                conn.execute(sa.text(f'DROP SCHEMA IF EXISTS "{name}" CASCADE'))
        engine.dispose()


# -- the commands ----------------------------------------------------------------------------

COMMANDS: dict[str, tuple[str, ...]] = {
    "run": ("run", "{job}", "--inline", "-q"),
    "submit": ("submit", "{job}"),
    "work": ("work", "--inline", "-q"),
    "resume": ("resume", "--inline", "-q"),
    "status": ("status",),
    "show": ("show", "1"),
    "export": ("export", "tiny", "--out", "{tmp}/out"),
    "db check": ("db", "check"),
}
READERS = ("status", "show", "export", "db check")
WRITERS = ("run", "submit", "work", "resume")
NOT_CREATING = ("work", "resume", "status", "show", "export")


def argv(template: tuple[str, ...], *, db: str, job: Path, tmp: Path) -> list[str]:
    args = [a.format(job=job, tmp=tmp) for a in template]
    return [*args, "--db", db]


# -- job files and overrides -------------------------------------------------------------------


def edit(old: str, new: str) -> str:
    assert old in TINY_JOB, old
    return TINY_JOB.replace(old, new)


JOB_CASES: list[tuple[str, str | bytes | None, tuple[str, ...], tuple[str, ...]]] = [
    # (id, job file body (None: no such file; b"": a directory), extra args, message fragments)
    ("malformed TOML", "[experiment\nname = 1", (), ("not valid TOML", "line 1")),
    ("unknown table", TINY_JOB + "\n[oops]\nx = 1\n", (), ("oops: unknown table",)),
    ("unknown key", edit("segments = 3", "segmnets = 3"), (), ("family.segmnets: unknown key",)),
    ("unknown family", edit('"arrowbot"', '"arowbot"'), (), ('unknown family "arowbot"',)),
    (
        "a module and attribute",  # never imported: only installed entry points are families
        edit('"arrowbot"', '"os:system"'),
        (),
        ("family.name", 'unknown family "os:system"', "entry point"),
    ),
    (
        "unknown algorithm",
        edit('"stochastic-pareto"', '"nsga9"'),
        (),
        ("algorithm.name", "unknown algorithm"),
    ),
    (
        "wrong type",
        edit("segments = 3", 'segments = "three"'),
        (),
        ("family.segments: expected an integer", '"three"'),
    ),
    (
        "bool for an integer",
        edit("replicates = 2", "replicates = true"),
        (),
        ("experiment.replicates: expected an integer",),
    ),
    (
        "out of range",
        edit("population = 6", "population = 1"),
        (),
        ("algorithm.population: expected an integer >= 2", "got 1"),
    ),
    (
        "probability out of range",
        TINY_JOB + "p_cc = 1.5\n",
        (),
        ("algorithm.p_cc: expected a number >= 0 and <= 1, got 1.5",),
    ),
    (
        "empty sweep",
        TINY_JOB + '\n[sweep]\n"family.p_morphology" = []\n',
        (),
        ("sweep.family.p_morphology: empty sweep",),
    ),
    (
        "sweep value not a list",
        TINY_JOB + '\n[sweep]\n"family.p_morphology" = 0.2\n',
        (),
        ("sweep.family.p_morphology: expected a list",),
    ),
    (
        "bad value in a sweep",
        TINY_JOB + '\n[sweep]\n"family.p_morphology" = [0.0, 7.0]\n',
        (),
        ("sweep.family.p_morphology", "sweep value 7.0"),
    ),
    (
        "unsweepable key",
        TINY_JOB + '\n[sweep]\n"experiment.seed" = [1, 2]\n',
        (),
        ("sweep.experiment.seed: cannot sweep",),
    ),
    (
        "contradicting parameters",
        edit("segments = 3", "segments = 3\nfixed_morphology = [1, 2, 3]\np_morphology = 0.2"),
        (),
        ("family.p_morphology: expected 0 when fixed_morphology is set",),
    ),
    ("missing key", edit("generations = 2", ""), (), ("experiment.generations: required",)),
    ("all-digit name", edit('name = "tiny"', 'name = "123"'), (), ("experiment.name", "digits")),
    ("no such file", None, (), ("no such file",)),
    ("a directory", b"", (), ("is a directory",)),
    ("not UTF-8", b"\xff\xfe[experiment]", (), ("cannot read", "utf-8")),
    ("--set without =", TINY_JOB, ("--set", "family.segments"), ("expected KEY=VALUE",)),
    ("--set without a table", TINY_JOB, ("--set", "segments=5"), ("must start with a table",)),
    (
        "--set of the wrong type",
        TINY_JOB,
        ("--set", "family.segments=five"),
        ("family.segments: expected an integer", '"five"'),
    ),
    (
        "--set out of range",
        TINY_JOB,
        ("--set", "experiment.generations=-1"),
        ("experiment.generations: expected an integer >= 0",),
    ),
    (
        "--set an empty sweep",
        TINY_JOB,
        ("--set", "sweep.family.p_morphology=[]"),
        ("sweep.family.p_morphology: empty sweep",),
    ),
    (
        "--set no seeds",
        TINY_JOB,
        ("--set", "experiment.seeds=[]"),
        ("experiment.seeds: must list at least one seed",),
    ),
    (
        "--set with a newline",
        TINY_JOB,
        ("--set", "fam\nily.x=1"),
        ("must start with a table", "\\n"),
    ),
    ("--name of digits", TINY_JOB, ("--name", "123"), ("experiment.name", "digits")),
]


def job_file(tmp: Path, body: str | bytes | None) -> Path:
    path = tmp / "bad.toml"
    if body is None:
        return path
    if body == b"":
        path.mkdir()
    elif isinstance(body, bytes):
        path.write_bytes(body)
    else:
        path.write_text(body, encoding="utf-8")
    return path


@pytest.mark.parametrize("where", ["missing", "populated"])
@pytest.mark.parametrize("command_", ["run", "submit"])
@pytest.mark.parametrize(
    "body, extra, says", [c[1:] for c in JOB_CASES], ids=[c[0] for c in JOB_CASES]
)
def test_a_bad_job_is_one_line_and_writes_nothing(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    command_: str,
    where: str,
    body: str | bytes | None,
    extra: tuple[str, ...],
    says: tuple[str, ...],
) -> None:
    job = job_file(tmp_path, body)
    db = sqlite_db(templates, where, tmp_path)
    unchanged(db)
    out = cli(*argv(COMMANDS[command_], db=db, job=job, tmp=tmp_path), *extra)
    line = assert_one_error_line(out, 2, *says)
    assert str(job) in line  # which file


def test_a_job_under_a_taken_name_is_refused(
    tmp_path: Path, unchanged: Callable[..., None], templates: dict[str, Path]
) -> None:
    job = write_job(tmp_path, TINY_JOB.replace("population = 6", "population = 8"), "j.toml")
    db = sqlite_db(templates, "populated", tmp_path)
    unchanged(db)
    for command_ in ("run", "submit"):
        out = cli(*argv(COMMANDS[command_], db=db, job=job, tmp=tmp_path))
        assert_one_error_line(out, 2, 'an experiment named "tiny" already exists', "--name")


# -- command-line usage ----------------------------------------------------------------------

USAGE_CASES = [
    ("run", "{job}", "--inline", "--workers", "0"),
    ("run", "{job}", "--lease-seconds", "0"),
    ("run",),
    ("submit", "{job}", "--bogus"),
    ("work", "--workers", "0"),
    ("resume", "--lease-seconds", "-5"),
    ("work", "--lease-seconds", "inf"),
    ("resume", "--lease-seconds", "1e308"),
    ("run", "{job}", "--inline", "--lease-seconds", "nan"),
    ("status", "--experiments", "tiny"),
    ("show", "one"),
    ("show",),
    ("export", "tiny"),
    ("export", "tiny", "--out", "{tmp}/out", "--format", "xml"),
    ("db", "check", "--bogus"),
    ("db", "nope"),
    ("nope",),
]


@pytest.mark.parametrize("template", USAGE_CASES, ids=" ".join)
def test_usage_errors_are_one_line(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    template: tuple[str, ...],
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = sqlite_db(templates, "populated", tmp_path)
    unchanged(db)
    args = [a.format(job=job, tmp=tmp_path) for a in template]
    if template[0] not in ("nope",) and template[:2] != ("db", "nope"):
        args += ["--db", db]
    line = assert_one_error_line(cli(*args), 2)
    assert line.endswith("--help)"), line  # what to do


@pytest.mark.parametrize("where", ["missing", "populated"])
@pytest.mark.parametrize("command_", ["run", "work", "resume"])
def test_inline_and_a_ray_address_exclude_each_other(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    command_: str,
    where: str,
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = sqlite_db(templates, where, tmp_path)
    unchanged(db)
    out = cli(*argv(COMMANDS[command_], db=db, job=job, tmp=tmp_path), "--ray-address", "x:1")
    assert_one_error_line(out, 2, "--inline and --ray-address exclude each other")


# -- unknown experiments and runs --------------------------------------------------------------

UNKNOWN_REFS = [
    (("show", "999"), "no run 999"),
    (("export", "nope", "--out", "{tmp}/out"), "no experiment 'nope'"),
    (("export", "77", "--out", "{tmp}/out", "--format", "csv"), "no experiment '77'"),
    (("status", "--experiment", "nope"), "no experiment 'nope'"),
    (("work", "--inline", "--experiment", "nope"), "no experiment 'nope'"),
    (("resume", "--inline", "--experiment", "nope"), "no experiment 'nope'"),
    # Beyond a 64-bit id (SQLite cannot even compare with it), or digits that are not ASCII.
    (("show", "99999999999999999999999"), "no run 99999999999999999999999"),
    (("status", "--experiment", "²"), "no experiment '²'"),
    (("export", "99999999999999999999999", "--out", "{tmp}/out"), "no experiment '9999"),
]


@pytest.mark.parametrize("template, says", UNKNOWN_REFS, ids=[" ".join(c[0]) for c in UNKNOWN_REFS])
def test_unknown_experiments_and_runs(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    template: tuple[str, ...],
    says: str,
) -> None:
    db = sqlite_db(templates, "populated", tmp_path)
    unchanged(db)
    out = cli(*argv(template, db=db, job=tmp_path, tmp=tmp_path))
    assert_one_error_line(out, 2, says, "evoplat status")


# -- databases ----------------------------------------------------------------------------------

NEWER = ("is at schema revision 9999, which is newer than this evoplat knows", "upgrade evoplat")
OLDER = ("is at schema revision 0001, this evoplat needs", "run: evoplat db upgrade --db")
FOREIGN = ("has tables but no evoplat schema revision", "not an evoplat database")
NO_SCHEMA = ("has no evoplat schema yet", "run: evoplat db upgrade --db")

# (database kind, commands, exit status, message fragments)
DB_CASES: list[tuple[str, tuple[str, ...], int, tuple[str, ...]]] = [
    ("newer", (*COMMANDS, "db upgrade"), 1, NEWER),
    ("old", tuple(COMMANDS), 1, OLDER),
    ("foreign", (*COMMANDS, "db upgrade"), 1, FOREIGN),
    ("empty", (*READERS, "work", "resume"), 1, NO_SCHEMA),
    # Only run and submit (and db upgrade) create a database: a mistyped --db creates nothing.
    ("missing", NOT_CREATING, 2, ("no database at", "new.db", "--db")),
    ("missing", ("db check",), 1, ("no database at", "new.db", "evoplat db upgrade --db")),
    ("nodir", NOT_CREATING, 2, ("no database at", "no-such-dir")),
    ("nodir", ("run", "submit"), 2, ("the directory", "no-such-dir", "does not exist")),
    ("notdb", (*COMMANDS, "db upgrade"), 1, ("runs.db", "file is not a database")),
]


def _db_case_params(cases: list[tuple[str, tuple[str, ...], int, tuple[str, ...]]]) -> list[Any]:
    return [
        pytest.param(kind, command_, code, says, id=f"{kind}-{command_}")
        for kind, commands, code, says in cases
        for command_ in commands
    ]


def _command(command_: str) -> tuple[str, ...]:
    return ("db", "upgrade") if command_ == "db upgrade" else COMMANDS[command_]


@pytest.mark.parametrize("kind, command_, code, says", _db_case_params(DB_CASES))
def test_a_database_evoplat_cannot_use_is_one_line_and_unchanged(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    kind: str,
    command_: str,
    code: int,
    says: tuple[str, ...],
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = sqlite_db(templates, kind, tmp_path)
    unchanged(db)
    out = cli(*argv(_command(command_), db=db, job=job, tmp=tmp_path))
    assert_one_error_line(out, code, *says)


PG_CASES: list[tuple[str, tuple[str, ...], int, tuple[str, ...]]] = [
    ("newer", (*COMMANDS, "db upgrade"), 1, NEWER),
    ("old", tuple(COMMANDS), 1, OLDER),
    ("foreign", (*COMMANDS, "db upgrade"), 1, FOREIGN),
    ("empty", (*READERS, "work", "resume"), 1, NO_SCHEMA),
]


@pytest.mark.postgres
@pytest.mark.parametrize("kind, command_, code, says", _db_case_params(PG_CASES))
def test_a_postgres_database_evoplat_cannot_use_is_one_line_and_unchanged(
    tmp_path: Path,
    unchanged: Callable[..., None],
    pg_databases: dict[str, str],
    kind: str,
    command_: str,
    code: int,
    says: tuple[str, ...],
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = pg_databases[kind]
    unchanged(db)
    out = cli(*argv(_command(command_), db=db, job=job, tmp=tmp_path))
    assert_one_error_line(out, code, *says, "database postgresql+psycopg://")


URL_CASES: list[tuple[str, tuple[str, ...], int, tuple[str, ...]]] = [
    # Nothing listens on port 1 of the loopback interface.
    (
        "postgresql+psycopg://postgres@127.0.0.1:1/x",
        (*COMMANDS, "db upgrade"),
        1,
        ("postgresql+psycopg://postgres@127.0.0.1:1/x", "connection failed", "port 1"),
    ),
    # Hosts that are not this machine: a name that cannot resolve (RFC 6761), and an address
    # of TEST-NET-1 (RFC 5737), which no server holds; here the connection is refused at once
    # (elsewhere it may take the 10 s connect timeout, so only one command tries it).
    (
        "postgresql+psycopg://postgres@nonexistent.invalid:5432/x",
        (*COMMANDS, "db upgrade"),
        1,
        ("nonexistent.invalid", "failed to resolve host"),
    ),
    (
        "postgresql+psycopg://postgres@192.0.2.1:5432/x",
        ("status",),
        1,
        ("postgresql+psycopg://postgres@192.0.2.1:5432/x",),
    ),
    (
        "mysql://root@127.0.0.1/x",
        (*COMMANDS, "db upgrade"),
        2,
        ("--db: unsupported database 'mysql'", "use sqlite:///FILE or postgresql+psycopg://"),
    ),
    (
        "postgresql+psycopg2://postgres@127.0.0.1:5432/test",
        (*COMMANDS, "db upgrade"),
        2,
        ("--db: unsupported driver 'psycopg2'", "postgresql+psycopg"),
    ),
    (
        "postgresql+psycopg://postgres@127.0.0.1:port/test",
        (*COMMANDS, "db upgrade"),
        2,
        ("--db: not a database URL", "'port'"),
    ),
    ("sqlite://", (*COMMANDS, "db upgrade"), 2, ("--db: sqlite:// is an in-memory database",)),
    (
        "sqlite:///:memory:",
        (*COMMANDS, "db upgrade"),
        2,
        ("--db: sqlite:///:memory: is an in-memory database",),
    ),
]


@pytest.mark.parametrize("url, command_, code, says", _db_case_params(URL_CASES))
def test_an_unusable_database_url_is_one_line(
    tmp_path: Path,
    unchanged: Callable[..., None],
    url: str,
    command_: str,
    code: int,
    says: tuple[str, ...],
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    unchanged()
    out = cli(*argv(_command(command_), db=url, job=job, tmp=tmp_path))
    assert_one_error_line(out, code, *says)


# -- a corrupt genome --------------------------------------------------------------------------

CORRUPT_CASES = [
    ("show", "2"),
    ("show", "2", "--json"),
    ("export", "tiny", "--out", "{tmp}/out"),
    ("export", "tiny", "--out", "{tmp}/deep/er/out", "--format", "csv"),
]


def _check_corrupt(out: Outcome, url: str) -> None:
    gid = best_genome(url, 2)
    assert_one_error_line(
        out,
        1,
        f"run 2, genome {gid}: the stored genome cannot be decoded",
        "arrowbot genome bytes",
        "changed outside evoplat",
    )


@pytest.mark.parametrize("template", CORRUPT_CASES, ids=" ".join)
def test_a_corrupt_genome_blob_is_one_line_naming_the_run_and_genome(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    template: tuple[str, ...],
) -> None:
    db = sqlite_db(templates, "corrupt", tmp_path)
    unchanged(db)
    _check_corrupt(cli(*argv(template, db=db, job=tmp_path, tmp=tmp_path)), db)


@pytest.mark.postgres
@pytest.mark.parametrize("template", CORRUPT_CASES[::2], ids=" ".join)
def test_a_corrupt_genome_blob_on_postgres(
    tmp_path: Path,
    unchanged: Callable[..., None],
    pg_databases: dict[str, str],
    template: tuple[str, ...],
) -> None:
    db = pg_databases["corrupt"]
    unchanged(db)
    _check_corrupt(cli(*argv(template, db=db, job=tmp_path, tmp=tmp_path)), db)


def test_the_other_commands_still_read_a_database_with_a_corrupt_genome(
    tmp_path: Path, templates: dict[str, Path]
) -> None:
    """Only what decodes the broken genome fails: the rest of the database stays readable."""
    db = sqlite_db(templates, "corrupt", tmp_path)
    for args in (("status",), ("show", "1"), ("db", "check")):
        out = cli(*args, "--db", db)
        assert out.code == 0, out.stderr


def test_resuming_a_run_with_a_corrupt_genome_is_one_line_and_writes_nothing(
    tmp_path: Path, unchanged: Callable[..., None], templates: dict[str, Path]
) -> None:
    db = sqlite_db(templates, "corrupt", tmp_path)
    unchanged(db)
    _check_corrupt(cli("resume", "--inline", "-q", "--db", db), db)


# -- Ray --------------------------------------------------------------------------------------

RAY_CASES = [
    # (command, database, expected fragments): nothing listens on port 1 of the loopback.
    ("run", "missing", ("no Ray cluster answers at 127.0.0.1:1", "ray start --head")),
    ("run", "populated", ("no Ray cluster answers at 127.0.0.1:1",)),
    ("work", "populated", ("no Ray cluster answers at 127.0.0.1:1",)),  # 2 queued runs
    ("resume", "populated", ("no Ray cluster answers at 127.0.0.1:1",)),  # 1 interrupted run
]


@pytest.mark.parametrize(
    "command_, where, says", RAY_CASES, ids=[f"{c}-{w}" for c, w, _ in RAY_CASES]
)
def test_a_ray_address_that_does_not_answer_writes_nothing(
    tmp_path: Path,
    unchanged: Callable[..., None],
    templates: dict[str, Path],
    command_: str,
    where: str,
    says: tuple[str, ...],
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = sqlite_db(templates, where, tmp_path)
    unchanged(db)
    template = tuple(a for a in COMMANDS[command_] if a != "--inline")
    out = cli(*argv(template, db=db, job=job, tmp=tmp_path), "--ray-address", "127.0.0.1:1")
    assert_one_error_line(out, 1, *says)


@pytest.mark.postgres
@pytest.mark.parametrize("command_", ["run", "work", "resume"])
def test_a_ray_address_that_does_not_answer_writes_nothing_on_postgres(
    tmp_path: Path, unchanged: Callable[..., None], pg_databases: dict[str, str], command_: str
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = pg_databases["populated"]
    unchanged(db)
    template = tuple(a for a in COMMANDS[command_] if a != "--inline")
    out = cli(*argv(template, db=db, job=job, tmp=tmp_path), "--ray-address", "127.0.0.1:1")
    assert_one_error_line(out, 1, "no Ray cluster answers at 127.0.0.1:1")


def test_a_ray_address_that_is_not_host_port(
    tmp_path: Path, unchanged: Callable[..., None], templates: dict[str, Path]
) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = sqlite_db(templates, "missing", tmp_path)
    unchanged(db)
    out = cli("run", str(job), "-q", "--db", db, "--ray-address", "nonsense")
    # Exit status 1 today (execution's ClusterUnavailableError); 2 would match "input you can
    # correct" - see the report.
    assert_one_error_line(out, None, "--ray-address 'nonsense': expected HOST:PORT")


# -- the console script itself ------------------------------------------------------------------


def test_the_console_script_prints_one_line_too(
    tmp_path: Path, unchanged: Callable[..., None], templates: dict[str, Path]
) -> None:
    """A sample of the cases above through the installed ``evoplat`` (its own entry point,
    real stderr, no test runner in between)."""
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    bad = job_file(tmp_path, edit("segments = 3", "segmnets = 3"))
    populated = sqlite_db(templates, "populated", tmp_path)
    notdb = tmp_path / "notdb.db"
    shutil.copy(templates["notdb"], notdb)
    unchanged(populated, _sqlite_url(notdb))
    cases: list[tuple[list[str], int, tuple[str, ...]]] = [
        (["run", str(bad), "--inline", "--db", "x.db"], 2, ("family.segmnets: unknown key",)),
        (
            ["run", str(job), "--workers", "0", "--db", "x.db"],
            2,
            ("--workers '0': must be at least 1", "--help)"),
        ),
        (["status", "--db", str(notdb)], 1, ("notdb.db", "file is not a database")),
        (["work", "--db", populated, "--ray-address", "127.0.0.1:1"], 1, ("127.0.0.1:1",)),
    ]
    outcomes = run_all([args for args, _, _ in cases], cwd=tmp_path)
    for (_, code, says), outcome in zip(cases, outcomes, strict=True):
        assert_one_error_line(outcome, code, *says)


def test_the_unknown_error_guard_hides_passwords(
    tmp_path: Path, unchanged: Callable[..., None], monkeypatch: pytest.MonkeyPatch
) -> None:
    """An error evoplat does not know (here: one the store does not translate) is one line,
    exit status 1, with the database's password masked."""
    import evoplat.store

    url = "postgresql+psycopg://someone:s3cretpw@127.0.0.1:1/x"

    def broken(db: str | None, *_: object, **__: object) -> object:
        raise RuntimeError(f"driver said: cannot use {db} (password s3cretpw)")

    monkeypatch.setattr(evoplat.store, "read_listing", broken)
    unchanged()
    line = assert_one_error_line(cli("status", "--db", url), 1, "unexpected RuntimeError", "-vv")
    assert "s3cretpw" not in line and "someone:***@127.0.0.1" in line


HUGE = "1" * 400  # an integer no float can hold


def test_a_number_too_large_for_a_float_is_one_line(tmp_path: Path) -> None:
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    db = str(tmp_path / "new.db")
    out = cli("submit", str(job), "--set", f"family.time_span={HUGE}", "--db", db)
    assert_one_error_line(out, 2, "family.time_span: expected a number")
    in_file = write_job(tmp_path, FRESH_JOB.replace("[family]", f"[family]\ntime_span = {HUGE}"))
    assert_one_error_line(cli("submit", str(in_file), "--db", db), 2, "family.time_span")
    out = cli(
        "evaluate",
        "arrowbot",
        "--set",
        f"time_span={HUGE}",
        input='{"morphology": [1, 2, 3], "controller": [' + ", ".join(["0"] * 18) + "]}\n",
    )
    assert_one_error_line(out, 2, "time_span")
    assert not Path(db).exists()


def test_a_job_file_with_a_byte_order_mark_says_so(tmp_path: Path) -> None:
    job = tmp_path / "bom.toml"
    job.write_bytes("\ufeff".encode() + FRESH_JOB.encode())
    db = tmp_path / "new.db"
    assert_one_error_line(cli("submit", str(job), "--db", str(db)), 2, "byte-order mark (BOM)")
    assert not db.exists()


def test_a_number_with_more_digits_than_python_reads_is_one_line(tmp_path: Path) -> None:
    digits = "1" * 5000  # beyond sys.get_int_max_str_digits()
    db = tmp_path / "new.db"
    in_file = write_job(tmp_path, FRESH_JOB.replace("generations = 2", f"generations = {digits}"))
    assert "generations = 1111" in in_file.read_text()
    assert_one_error_line(cli("submit", str(in_file), "--db", str(db)), 2, "too many digits")
    job = write_job(tmp_path, FRESH_JOB, "fresh.toml")
    out = cli("submit", str(job), "--set", f"experiment.generations={digits}", "--db", str(db))
    assert_one_error_line(out, 2, "experiment.generations: expected an integer")
    genome = '{"morphology": [1, 2, ' + digits + '], "controller": [' + ", ".join(["0"] * 18)
    out = cli("evaluate", "arrowbot", input=genome + "]}\n")
    assert_one_error_line(out, 2, "stdin line 1: a number with too many digits")
    assert not db.exists()
