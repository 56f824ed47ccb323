"""The schema comes from Alembic: models and migrations agree, other revisions are refused."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from evoplat.errors import NotFoundError, SchemaMismatchError
from evoplat.store import SqlStore, open_store
from evoplat.store._models import metadata
from evoplat.store._schema import alembic_config, alembic_head, head_revision

from dbdump import query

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


def test_the_committed_revision_0001_database_opens_and_reads(tmp_path: Path) -> None:
    """A database written at revision 0001 (tests/store/fixtures/rev0001.db) stays readable;
    later revisions upgrade it in this test."""
    copy = tmp_path / "old.db"
    shutil.copy(FIXTURES / "rev0001.db", copy)
    store = SqlStore(f"sqlite:///{copy}")
    _before, after = store.upgrade_schema()
    assert after == head_revision()
    exp = store.experiment("small")
    runs = store.runs(exp.id)
    assert len(runs) == 4 and {r.status for r in runs} == {"finished"}
    assert len(list(store.rows("genomes", [runs[0].id]))) > 12
    assert len(list(store.rows("population", [runs[0].id]))) == 13 * 12
    store.close()


def test_every_revision_downgrades_and_upgrades_again_without_losing_rows(tmp_path: Path) -> None:
    copy = tmp_path / "old.db"
    shutil.copy(FIXTURES / "rev0001.db", copy)
    url = f"sqlite:///{copy}"
    SqlStore(url).upgrade_schema()

    def counts() -> tuple[object, ...]:
        with sqlite3.connect(copy) as conn:
            return tuple(
                conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
                for t in ("genomes", "generations", "population", "fronts")
            )

    def ddl(table: str) -> str:
        with sqlite3.connect(copy) as conn:
            return str(
                conn.execute("SELECT sql FROM sqlite_master WHERE name = ?", (table,)).fetchone()[0]
            )

    before = counts()
    assert before[0] > 0 and "WITHOUT ROWID" not in ddl("genomes")
    engine = sa.create_engine(url)
    for target in ("0001", "head"):
        with engine.begin() as conn:
            config = alembic_config(conn)
            if target == "head":
                command.upgrade(config, target)
            else:
                command.downgrade(config, target)
        assert counts() == before
        assert ("WITHOUT ROWID" in ddl("genomes")) == (target == "0001")
    engine.dispose()
