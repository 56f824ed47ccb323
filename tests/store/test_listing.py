"""The listing reader (``evoplat status``): the records the SQL store gives, read with the
database's own driver (sqlite3, psycopg) and no SQLAlchemy, and the same refusals with the same
messages, on SQLite and on Postgres."""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import psycopg
import pytest
import sqlalchemy as sa
from sqlalchemy.engine import make_url

from evoplat.errors import (
    DatabaseUnavailableError,
    EvoplatError,
    InputError,
    NotFoundError,
    SchemaMismatchError,
    StoreError,
)
from evoplat.records import GenerationRecord, GenomeRecord, NewExperiment, NewRun
from evoplat.store import (
    SqlStore,
    _listing,
    _tables,
    open_store,
    read_listing,
    resolve_url,
    sqlite_path,
)
from evoplat.store._database import _SERVER_CLOCK
from evoplat.store._url import plain_url

from conftest import postgres_base_url
from dbdump import execute
from sample_jobs import run_params
from waiting import wait_until

PARAMS = run_params()


def new_experiment(name: str, runs: int) -> NewExperiment:
    return NewExperiment(
        name=name,
        spec={"document": {"experiment": {"name": name}}},
        job_file=None if runs == 0 else "job.toml",
        code_version="test",
        seed=len(name),
        runs=tuple(
            NewRun(i // 2, i % 2, 100 + i, PARAMS, {"family.segments": i // 2}) for i in range(runs)
        ),
    )


def generation(run_id: int, g: int) -> GenerationRecord:
    genomes = [
        GenomeRecord(
            genome_id=g * 2 + k,
            local_id=g * 2 + k,
            parent_id=None if g == 0 else k,
            lineage_id=k,
            birth_generation=g,
            operator="init-dense" if g == 0 else "controller-insert",
            data=bytes([2, k, 1]),
            metrics={"error": -1.0 - g - k, "connections": float(k)},
        )
        for k in range(2)
    ]
    ids = [x.genome_id for x in genomes]
    return GenerationRecord.of(
        run_id=run_id,
        generation=g,
        genomes=genomes,
        population=ids,
        front=ids[:1],
        best_genome_id=ids[0],
        summary={"best_error": -1.0 - g, "inf": float("inf")},
        checkpoint={"generation": g + 1},
    )


@pytest.fixture
def filled(db_url: str) -> Iterator[str]:
    """Five experiments: ``alpha`` with a run in each state (finished after 2 generations,
    failed, running with a live lease after generation 0, interrupted, queued), ``beta`` whose
    running run's lease has expired, an experiment without runs, and two named ``12`` and
    ``²`` (names that look like ids)."""
    store = open_store(db_url)
    try:
        alpha = store.create_experiment(new_experiment("alpha", runs=6))
        done, failed, held, stopped, _queued, _queued2 = store.runs(alpha.id)
        me = "here:1:1.00:aa"
        claimed = store.claim_runs(me, limit=4, lease_seconds=3600)
        assert [r.id for r in claimed] == [done.id, failed.id, held.id, stopped.id]
        for g in range(3):
            store.record_generation(me, generation(done.id, g), 3600)
        store.finish_run(me, done.id)
        store.record_generation(me, generation(failed.id, 0), 3600)
        store.fail_run(me, failed.id, "evaluation failed: the genome\nwas too long")
        store.record_generation(me, generation(held.id, 0), 3600)
        store.release_runs(me, [stopped.id], "interrupted")
        beta = store.create_experiment(new_experiment("beta", runs=2))
        (late,) = store.claim_runs(
            "gone:2:2.00:bb", limit=1, lease_seconds=1.0, experiment_id=beta.id
        )
        store.create_experiment(new_experiment("empty", runs=0))
        store.create_experiment(new_experiment("12", runs=1))
        store.create_experiment(new_experiment("²", runs=1))
        wait_until(
            lambda: store.clock() > (store.run(late.id).lease_expires_at or 0),
            "the 1 s lease of beta's run to expire",
        )
    finally:
        store.close()
    yield db_url


def refusal(read: Callable[[], object]) -> tuple[type[BaseException], str]:
    with pytest.raises(EvoplatError) as info:
        read()
    return type(info.value), str(info.value)


def test_the_listing_is_the_store_s_records(filled: str) -> None:
    assert plain_url(filled) is not None  # read with the driver, not through the SQL store
    listing = read_listing(filled)
    store = open_store(filled, read_only=True)
    try:
        assert listing.url == store.url
        assert listing.experiments == store.experiments()
        assert listing.runs == {e.id: store.runs(e.id) for e in store.experiments()}
        assert abs(store.clock() - listing.clock) < 60
        alpha = store.experiment("alpha")
        for ref in ("alpha", alpha.id, str(alpha.id), "12", "²", store.experiment("12").id):
            one = read_listing(filled, ref)
            assert one.experiments == [store.experiment(ref)]
            assert one.runs == {one.experiments[0].id: store.runs(one.experiments[0].id)}
    finally:
        store.close()
    assert [e.name for e in listing.experiments] == ["alpha", "beta", "empty", "12", "²"]
    assert listing.experiments[0].run_counts == {
        "finished": 1,
        "failed": 1,
        "running": 1,
        "interrupted": 1,
        "queued": 2,
    }
    assert listing.experiments[2].run_counts == {} and listing.runs[listing.experiments[2].id] == []
    done, failed, held, *_ = listing.runs[listing.experiments[0].id]
    assert done.generation == 2 and done.summary == {"best_error": -3.0, "inf": float("inf")}
    assert failed.error == "evaluation failed: the genome\nwas too long"
    assert held.lease_owner == "here:1:1.00:aa" and held.lease_expires_at is not None
    (late, _) = listing.runs[listing.experiments[1].id]
    assert late.status == "running" and (late.lease_expires_at or 0) < listing.clock


def test_the_listing_writes_nothing(filled: str) -> None:
    """Read-only: a SQLite file comes back byte for byte, without a ``-wal`` left behind."""
    path = sqlite_path(resolve_url(filled))
    before = Path(path).read_bytes() if path else b""
    read_listing(filled)
    if path:
        assert Path(path).read_bytes() == before
        assert not Path(path + "-wal").exists()


def test_the_statements_read_the_store_s_columns() -> None:
    """The listing's statements spell out every column of the tables (and the server's clock
    is the SQL store's)."""
    assert tuple(_tables.experiments.c.keys()) == _listing.EXPERIMENT_NAMES
    assert (*_tables.runs.c.keys(), "experiment_name", "summary") == _listing.RUN_NAMES
    assert _listing._POSTGRES["clock"] == _SERVER_CLOCK
    for name, sql in _listing._SQLITE.items():
        assert _listing._POSTGRES[name] == sql.replace("?", "%s") or name == "tables"


def test_the_tables_checked_are_the_inspector_s(db_url: str) -> None:
    """The emptiness of a database is judged on the tables SQLAlchemy's inspector lists: the
    default schema's, not views."""
    store = open_store(db_url)
    store.close()
    engine = sa.create_engine(db_url)
    try:
        with engine.begin() as conn:
            conn.execute(sa.text("CREATE VIEW a_view AS SELECT 1 AS x"))
            conn.execute(sa.text("CREATE TABLE extra (x INTEGER)"))
            names = sorted(sa.inspect(conn).get_table_names())
            statements = _listing._SQLITE if db_url.startswith("sqlite") else _listing._POSTGRES
            sql = statements["tables"]
            assert sorted(r[0] for r in conn.exec_driver_sql(sql)) == names
            assert "extra" in names and "a_view" not in names
    finally:
        engine.dispose()


# -- refusals ---------------------------------------------------------------------------------

VERSIONS = "CREATE TABLE alembic_version (version_num VARCHAR(32) NOT NULL)"

BROKEN: dict[str, tuple[list[str], str]] = {
    "empty": ([], "has no evoplat schema yet; run: evoplat db upgrade"),
    "other tables": (["CREATE TABLE foo (x INTEGER)"], "it is not an evoplat database"),
    "only a view": (["CREATE VIEW v AS SELECT 1 AS x"], "has no evoplat schema yet"),
    "an older revision": (
        [VERSIONS, "INSERT INTO alembic_version VALUES ('0002')"],
        "is at schema revision 0002, this evoplat needs 0004; run: evoplat db upgrade",
    ),
    "a newer revision": (
        [VERSIONS, "INSERT INTO alembic_version VALUES ('9999')"],
        "which is newer than this evoplat knows (0004)",
    ),
    "several revisions": (
        [
            VERSIONS,
            "INSERT INTO alembic_version VALUES ('0002')",
            "INSERT INTO alembic_version VALUES ('0003')",
        ],
        "several schema revisions (0002, 0003)",
    ),
    "no revision": ([VERSIONS], "has tables but no evoplat schema revision"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_a_database_at_another_revision_is_refused_alike(db_url: str, case: str) -> None:
    statements, says = BROKEN[case]
    path = sqlite_path(resolve_url(db_url))
    if path:
        Path(path).touch()
    execute(db_url, *statements)
    assert plain_url(db_url) is not None
    got = refusal(lambda: read_listing(db_url))
    assert got == refusal(lambda: _listing._through_store(db_url, None))
    assert got[0] is SchemaMismatchError and says in got[1]


@pytest.mark.parametrize("ref", ["nope", "99999999999999999999999", "0", "-1", ""])
def test_an_unknown_experiment_is_refused_alike(filled: str, ref: str) -> None:
    got = refusal(lambda: read_listing(filled, ref))
    assert got == refusal(lambda: _listing._through_store(filled, ref))
    assert got == (NotFoundError, f"no experiment {ref!r} (see: evoplat status)")


def sqlite_case(tmp_path: Path, case: str) -> str:
    path = tmp_path / "case.db"
    if case == "a directory":
        path.mkdir()
    elif case == "not a database":
        path.write_bytes(b"these are not the bytes of a SQLite database\n" * 200)
    elif case == "a bare path":
        open_store(str(path)).close()
        return str(path)
    elif case == "an @ in the name (through the SQL store)":
        path = tmp_path / "a@b.db"
        open_store(str(path)).close()
    return f"sqlite:///{path}"


SQLITE_CASES = {
    "no file": (NotFoundError, "no database at "),
    "a directory": (InputError, "a directory, not a SQLite file"),
    "not a database": (StoreError, "file is not a database"),
}


@pytest.mark.parametrize("case", list(SQLITE_CASES))
def test_a_sqlite_file_that_cannot_be_read_is_refused_alike(tmp_path: Path, case: str) -> None:
    url = sqlite_case(tmp_path, case)
    got = refusal(lambda: read_listing(url))
    assert got == refusal(lambda: _listing._through_store(url, None))
    kind, says = SQLITE_CASES[case]
    assert got[0] is kind and says in got[1], got
    assert sorted(p.name for p in tmp_path.iterdir()) == (
        [] if case == "no file" else ["case.db"]
    )  # nothing made, no -wal left


@pytest.mark.parametrize("case", ["a bare path", "an @ in the name (through the SQL store)"])
def test_other_spellings_read_alike(tmp_path: Path, case: str) -> None:
    url = sqlite_case(tmp_path, case)
    assert (plain_url(url) is None) == ("@" in url)
    got, want = read_listing(url), _listing._through_store(url, None)
    assert (got.url, got.experiments, got.runs) == (want.url, want.experiments, want.runs)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def with_netloc(
    base: str, netloc: str | None = None, path: str | None = None, query: str = ""
) -> str:
    parts = urlsplit(base)
    return urlunsplit(
        (parts.scheme, netloc or parts.netloc, parts.path if path is None else path, query, "")
    )


def postgres_cases(base: str) -> dict[str, tuple[str, type[BaseException], str]]:
    host = make_url(base).host or "127.0.0.1"
    user = make_url(base).username or "postgres"
    closed = f"{user}:s3cret@{host}:{free_port()}"
    return {
        "nothing listens (its password masked)": (
            with_netloc(base, closed),
            DatabaseUnavailableError,
            f"{user}:***@",
        ),
        "a password in the query (masked)": (
            with_netloc(base, f"{user}@{host}:{free_port()}", query="password=s3cret"),
            DatabaseUnavailableError,
            "password=***",
        ),
        "no such database": (
            with_netloc(base, path="/no_such_database_here"),
            DatabaseUnavailableError,
            'database "no_such_database_here" does not exist',
        ),
        "a setting the server does not know": (
            with_netloc(base, query="options=-cno_such_setting%3D1"),
            DatabaseUnavailableError,
            'unrecognized configuration parameter "no_such_setting"',
        ),
        "a connection parameter libpq does not know": (
            with_netloc(base, query="no_such_parameter=1"),
            StoreError,
            'invalid connection option "no_such_parameter"',
        ),
        "no driver named": (
            with_netloc(base, closed).replace("postgresql+psycopg://", "postgresql://", 1),
            DatabaseUnavailableError,
            f"postgresql+psycopg://{user}:***@",
        ),
    }


POSTGRES_CASES = [
    "nothing listens (its password masked)",
    "a password in the query (masked)",
    "no such database",
    "a setting the server does not know",
    "a connection parameter libpq does not know",
    "no driver named",
]


@pytest.mark.parametrize("case", POSTGRES_CASES)
def test_a_postgres_server_that_refuses_is_refused_alike(case: str) -> None:
    base = postgres_base_url()
    if base is None:
        pytest.skip("EVOPLAT_TEST_POSTGRES_URL is not set")
    url, kind, says = postgres_cases(base)[case]
    assert plain_url(url) is not None
    got = refusal(lambda: read_listing(url))
    assert got == refusal(lambda: _listing._through_store(url, None))
    assert got[0] is kind and says in got[1], got
    assert "s3cret" not in got[1]


def test_a_lost_postgres_session_is_tried_again(
    postgres_url: str, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A session the server ends (here: just after it connected) is opened again, as every
    operation of the SQL store is."""
    store = open_store(postgres_url)
    try:
        store.create_experiment(new_experiment("alpha", runs=2))
        want = _listing._through_store(postgres_url, None)
    finally:
        store.close()
    real = psycopg.connect
    opened: list[psycopg.Connection[Any]] = []

    def connect(*args: Any, **kwargs: Any) -> psycopg.Connection[Any]:
        conn = real(*args, **kwargs)
        opened.append(conn)
        if len(opened) == 1:
            pid = conn.info.backend_pid
            with real(*args, **kwargs, autocommit=True) as admin:
                admin.execute("SELECT pg_terminate_backend(%s)", (pid,))
                wait_until(
                    lambda: (
                        not admin.execute(
                            "SELECT 1 FROM pg_stat_activity WHERE pid = %s", (pid,)
                        ).fetchall()
                    ),
                    "the terminated backend to leave pg_stat_activity",
                )
        return conn

    monkeypatch.setattr(psycopg, "connect", connect)
    got = read_listing(postgres_url)
    assert len(opened) == 2
    assert (got.experiments, got.runs) == (want.experiments, want.runs)
    assert "trying again" in caplog.text


# -- URLs -------------------------------------------------------------------------------------

PLAIN = [
    "runs.db",
    "/tmp/x/runs.db",
    "sqlite:///runs.db",
    "sqlite:////tmp/runs.db",
    "sqlite+pysqlite:////tmp/runs.db",
    "sqlite:///C:x.db",
    "sqlite:///a b/#c.db",
    "postgresql+psycopg://postgres@127.0.0.1:5432/test",
    "postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3Dt_1",
    "postgresql+psycopg://u:p.w-x~y_z@db.example.org/evo?sslmode=require&connect_timeout=3",
    "postgresql+psycopg://u:@h/d",
    "postgresql+psycopg://u@h/",
    "postgresql+psycopg://u@h",
    "postgresql+psycopg://:5433/d",
    "postgresql+psycopg:///d",
    "postgresql+psycopg://u@h/d?a=",
    "postgresql://postgres:secret@127.0.0.1:5432/test",
    "postgres://postgres@127.0.0.1/test",
    "postgres+psycopg://postgres@127.0.0.1/test?sslmode=disable",
]

NOT_PLAIN = [
    "a@b.db",
    "a%20b.db",
    "sqlite:///a?b",
    "sqlite://",
    "sqlite:///",
    ":memory:",
    "sqlite://host/x.db",
    "SQLITE:///x.db",
    "mysql://u@h/db",
    "postgresql+psycopg2://u@h/db",
    "postgresql://u:p@x@h/db",
    "postgresql+psycopg://u:secret@h:abc/db",
    "postgresql+psycopg://u:p%40ss@h/db",
    "postgresql+psycopg://u@[::1]:5432/db",
    "postgresql+psycopg://u@h:05432/db",
    "postgresql+psycopg://u@h/d?host=a&host=b",
    "postgresql+psycopg://u@h/d?port=1",
    "postgresql+psycopg://u@h/d?a=1&a=2",
    "postgresql+psycopg://u@h/d?a=1+2",
    "postgresql://u@h/d?sslmode=require",
    "postgresql+psycopg://ü@h/d",
]


@pytest.mark.parametrize("url", PLAIN)
def test_a_plain_url_is_read_as_sqlalchemy_reads_it(url: str) -> None:
    plain = plain_url(url)
    assert plain is not None
    resolved = resolve_url(url)
    assert plain.url == resolved
    assert plain.sqlite_path == sqlite_path(resolved)
    if plain.sqlite_path is None:
        parsed = make_url(resolved)
        engine = sa.create_engine(parsed)
        try:
            _cargs, cparams = engine.dialect.create_connect_args(parsed)
        finally:
            engine.dispose()
        cparams.pop("context", None)
        assert plain.connect_args == cparams


@pytest.mark.parametrize("url", NOT_PLAIN)
def test_any_other_url_is_left_to_sqlalchemy(url: str) -> None:
    assert plain_url(url) is None


def test_the_default_and_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("EVOPLAT_DB", raising=False)
    default = plain_url(None)
    assert default is not None and default.sqlite_path == "evoplat.db"
    assert default.url == resolve_url(None) == "sqlite:///evoplat.db"
    monkeypatch.setenv("EVOPLAT_DB", "elsewhere.db")
    given = plain_url(None)
    assert given is not None and given.url == resolve_url(None) == "sqlite:///elsewhere.db"


def test_the_sql_store_is_not_imported() -> None:
    """Only reading through the SQL store (a URL that is not plain) imports it."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from evoplat.store import read_listing\n"
        "try:\n"
        "    read_listing(sys.argv[1])\n"
        "except Exception as exc:\n"
        "    print(type(exc).__name__, exc)\n"
        "print(sorted(m for m in ('sqlalchemy', 'alembic', 'psycopg') if m in sys.modules))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, "/nonexistent/runs.db"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "[]"
    assert proc.stdout.startswith("NotFoundError no database at /nonexistent/runs.db")


def test_the_store_package_imports_the_sql_store_on_first_use() -> None:
    import evoplat.store

    assert evoplat.store.SqlStore is SqlStore
    assert evoplat.store.open_store is open_store
    with pytest.raises(AttributeError):
        evoplat.store.no_such_name  # noqa: B018
