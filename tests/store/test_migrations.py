"""The schema comes from Alembic: models and migrations agree, other revisions are refused."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from evoplat.errors import NotFoundError, SchemaMismatchError
from evoplat.store import SqlStore, open_store, sqlite_path
from evoplat.store._models import metadata
from evoplat.store._schema import alembic_config, alembic_head, head_revision

from dbdump import execute, query

FIXTURES = Path(__file__).parent / "fixtures"


def test_the_expected_revision_is_alembics_head() -> None:
    """HEAD_REVISION (read without Alembic, for a fast start) is the migrations' head."""
    assert head_revision() == alembic_head()


def test_the_revision_is_read_as_alembic_reads_it(db_url: str) -> None:
    store = open_store(db_url)
    assert store.schema()[0] == head_revision()
    store.close()
    engine = sa.create_engine(db_url)
    with engine.connect() as conn:
        assert MigrationContext.configure(conn).get_current_revision() == head_revision()
    engine.dispose()


def test_models_and_migrations_agree(db_url: str) -> None:
    store = open_store(db_url)
    store.close()
    engine = sa.create_engine(db_url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), metadata)
    engine.dispose()
    assert diff == []


def test_views_exist(db_url: str) -> None:
    store = open_store(db_url)
    assert query(db_url, "SELECT count(*) FROM population") == [(0,)]
    assert query(db_url, "SELECT count(*) FROM fronts") == [(0,)]
    store.close()


def test_an_empty_database_is_created_only_when_asked(sqlite_url: str, postgres_url: str) -> None:
    with pytest.raises(NotFoundError, match="no database at"):
        open_store(sqlite_url, initialize=False)
    with pytest.raises(SchemaMismatchError, match="run: evoplat db upgrade"):
        open_store(postgres_url, initialize=False)
    store = open_store(sqlite_url)
    assert store.schema() == (head_revision(), head_revision(), False)
    store.close()


def test_a_newer_revision_is_refused(db_url: str) -> None:
    open_store(db_url).close()
    engine = sa.create_engine(db_url)
    with engine.begin() as conn:
        conn.execute(sa.text("UPDATE alembic_version SET version_num = '9999'"))
    engine.dispose()
    with pytest.raises(SchemaMismatchError, match="newer than this evoplat knows"):
        open_store(db_url)
    with pytest.raises(SchemaMismatchError, match="newer than this evoplat knows"):
        SqlStore(db_url).upgrade_schema()


def test_a_foreign_database_is_refused(sqlite_url: str) -> None:
    engine = sa.create_engine(sqlite_url)
    with engine.begin() as conn:
        conn.execute(sa.text("CREATE TABLE something (x INTEGER)"))
    engine.dispose()
    with pytest.raises(SchemaMismatchError, match="not an evoplat database"):
        open_store(sqlite_url)
    with pytest.raises(SchemaMismatchError, match="not an evoplat database"):
        SqlStore(sqlite_url).upgrade_schema()


TABLES_0001 = (
    "experiments",
    "runs",
    "genomes",
    "generations",
    "checkpoints",
    "evaluation_failures",
)
"""The tables of revision 0001 (the fixture's), whose rows every later revision keeps."""

VIEWS = ("population", "fronts")


def contents(url: str, names: tuple[str, ...] = TABLES_0001 + VIEWS) -> dict[str, list[Any]]:
    """Every row of each table or view in ``names``, in primary-key order (views: all columns),
    as plain tuples: equal on SQLite and Postgres when the stored values are equal."""
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            meta = sa.MetaData()
            meta.reflect(conn, only=list(names), views=True)
            out = {}
            for name in names:
                table = meta.tables[name]
                order = list(table.primary_key.columns) or list(table.columns)
                rows = conn.execute(sa.select(table).order_by(*order)).all()
                out[name] = [tuple(row) for row in rows]
            return out
    finally:
        engine.dispose()


def revision_of(url: str) -> str | None:
    """The revision Alembic reads from the database at ``url``."""
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


def fixture_0001_at(url: str) -> None:
    """Make the empty database at ``url`` a copy of tests/store/fixtures/rev0001.db at revision
    0001: on SQLite the file itself, on Postgres the 0001 schema with the file's rows."""
    path = sqlite_path(url)
    if path is not None:
        shutil.copy(FIXTURES / "rev0001.db", path)
        return
    rows = contents(f"sqlite:///{FIXTURES / 'rev0001.db'}", TABLES_0001)
    engine = sa.create_engine(url)
    try:
        with engine.begin() as conn:
            command.upgrade(alembic_config(conn), "0001")
            meta = sa.MetaData()
            meta.reflect(conn, only=list(TABLES_0001))
            for name in TABLES_0001:  # in foreign-key order
                table = meta.tables[name]
                keys = [c.name for c in table.columns]
                if rows[name]:
                    conn.execute(
                        table.insert(), [dict(zip(keys, r, strict=True)) for r in rows[name]]
                    )
    finally:
        engine.dispose()


def assert_same_rows(got: dict[str, list[Any]], expected: dict[str, list[Any]]) -> None:
    """The same tables with the same rows, naming the first table and row that differ."""
    assert got.keys() == expected.keys()
    for name, rows in expected.items():
        assert len(got[name]) == len(rows), f"{name}: {len(got[name])} rows, not {len(rows)}"
        for a, b in zip(got[name], rows, strict=True):
            assert a == b, f"{name}: the row keyed {b[:2]} changed"


@pytest.fixture(scope="module")
def rows_0001() -> dict[str, list[Any]]:
    """The committed revision-0001 database's rows, read from the file with no migration."""
    rows = contents(f"sqlite:///{FIXTURES / 'rev0001.db'}")
    assert all(rows[name] for name in ("experiments", "runs", "genomes", "generations"))
    return rows


def test_the_committed_revision_0001_database_upgrades_with_every_row_unchanged(
    db_url: str, rows_0001: dict[str, list[Any]]
) -> None:
    """A database written at revision 0001 (tests/store/fixtures/rev0001.db), on SQLite or
    loaded into Postgres at 0001, upgrades to the head keeping every row as it was, and
    evoplat then reads what was written."""
    fixture_0001_at(db_url)
    assert revision_of(db_url) == "0001"
    assert_same_rows(contents(db_url), rows_0001)
    store = SqlStore(db_url)
    try:
        assert store.upgrade_schema() == ("0001", head_revision())
        assert revision_of(db_url) == head_revision()
        assert_same_rows(contents(db_url), rows_0001)
        assert query(db_url, "SELECT count(*) FROM lineages") == [(0,)]
        # Read through evoplat, the runs are the fixture's, genome for genome.
        exp = store.experiment("small")
        runs = store.runs(exp.id)
        assert len(runs) == 4 and {r.status for r in runs} == {"finished"}
        for run in runs:
            genomes = [tuple(g) for g in store.rows("genomes", [run.id])]
            assert genomes == [g for g in rows_0001["genomes"] if g[0] == run.id]
            assert len(list(store.rows("population", [run.id]))) == 13 * 12
    finally:
        store.close()


def test_every_revision_downgrades_and_upgrades_again_without_changing_rows(
    db_url: str, rows_0001: dict[str, list[Any]]
) -> None:
    fixture_0001_at(db_url)
    SqlStore(db_url).upgrade_schema()
    path = sqlite_path(db_url)

    def without_rowid() -> bool | None:
        """Whether SQLite keeps genomes WITHOUT ROWID (None on Postgres, which has no such)."""
        if path is None:
            return None
        with sqlite3.connect(path) as conn:
            (ddl,) = conn.execute("SELECT sql FROM sqlite_master WHERE name = 'genomes'").fetchone()
        return "WITHOUT ROWID" in str(ddl)

    assert_same_rows(contents(db_url), rows_0001)
    assert without_rowid() in (False, None)
    engine = sa.create_engine(db_url)
    try:
        for target in ("0001", "head"):
            with engine.begin() as conn:
                config = alembic_config(conn)
                if target == "head":
                    command.upgrade(config, target)
                else:
                    command.downgrade(config, target)
            assert revision_of(db_url) == (head_revision() if target == "head" else "0001")
            assert_same_rows(contents(db_url), rows_0001)
            if path is not None:
                assert without_rowid() == (target == "0001")
    finally:
        engine.dispose()


ID_COLUMNS = {
    "experiments": {"id"},
    "runs": {"id", "experiment_id"},
    "genomes": {"run_id", "genome_id", "parent_id", "lineage_id"},
    "generations": {"run_id", "best_genome_id"},
    "checkpoints": {"run_id"},
    "lineages": {"run_id", "lineage_id", "parent_lineage_id"},
    "evaluation_failures": {"id", "run_id", "genome_id"},
}
"""Every column holding an id: 64-bit from revision 0004 on."""


def column_types(url: str) -> dict[tuple[str, str], str]:
    """The declared type of every column of the evoplat tables, as the database names it."""
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            inspector = sa.inspect(conn)
            return {
                (table, c["name"]): str(c["type"]).upper()
                for table in ID_COLUMNS
                for c in inspector.get_columns(table)
            }
    finally:
        engine.dispose()


def test_a_revision_0003_database_with_rows_upgrades_to_64_bit_ids(
    db_url: str, rows_0001: dict[str, list[Any]]
) -> None:
    """Postgres: every id column (and the sequences that give ids, and the views' genome ids)
    becomes BIGINT, every row kept; ids beyond 2^31 are then stored. SQLite: nothing changes
    (INTEGER is 64-bit there, and an INTEGER PRIMARY KEY must stay the rowid)."""
    fixture_0001_at(db_url)
    engine = sa.create_engine(db_url)
    try:
        with engine.begin() as conn:
            command.upgrade(alembic_config(conn), "0003")
    finally:
        engine.dispose()
    assert revision_of(db_url) == "0003"
    before = column_types(db_url)
    assert_same_rows(contents(db_url), rows_0001)
    store = SqlStore(db_url)
    try:
        assert store.upgrade_schema() == ("0003", head_revision())
    finally:
        store.close()
    assert head_revision() == "0004"
    assert_same_rows(contents(db_url), rows_0001)
    after = column_types(db_url)
    ids = {(table, column) for table, columns in ID_COLUMNS.items() for column in columns}
    sqlite = sqlite_path(db_url) is not None
    if sqlite:
        assert after == before
        assert {after[c] for c in ids} == {"INTEGER"}
    else:
        assert {before[c] for c in ids} == {"INTEGER"}
        assert {after[c] for c in ids} == {"BIGINT"}
        assert {k: v for k, v in after.items() if k not in ids} == {
            k: v for k, v in before.items() if k not in ids
        }
        sequences = query(
            db_url,
            "SELECT data_type FROM information_schema.sequences "
            "WHERE sequence_schema = current_schema()",
        )
        assert sorted(sequences) == [("bigint",)] * 3
    big = 2**40
    run, gid = min(r[:2] for r in rows_0001["genomes"])
    execute(
        db_url,
        f"INSERT INTO genomes SELECT run_id, {big}, local_id, genome_id, {big}, "
        f"birth_generation, operator, data, metrics FROM genomes "
        f"WHERE run_id = {run} AND genome_id = {gid}",
        f"UPDATE generations SET population = '[{big}]', best_genome_id = {big} "
        f"WHERE run_id = {run} AND generation = 0",
    )
    assert query(db_url, f"SELECT parent_id FROM genomes WHERE genome_id = {big}") == [(gid,)]
    assert query(
        db_url, f"SELECT genome_id FROM population WHERE run_id = {run} AND generation = 0"
    ) == [(big,)]
