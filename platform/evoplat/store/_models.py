"""The tables (SQLAlchemy Core): private to the SQL store. The schema itself comes only from
Alembic migrations; ``tests/store/test_migrations.py`` checks that these tables and the
migrations agree.

JSON values are stored as text written by :mod:`json` (exact float round trip on every
backend); genomes as the family's compact bytes; population and front membership as JSON
arrays in the generation's row (one row per generation instead of one per member: recording is
the driver's hot path), expanded by the views ``population`` and ``fronts``. Times are UNIX
seconds (float) from the writer's clock.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    Column,
    Double,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Table,
    Text,
)

# Core tables, not ORM classes: the store writes and reads with Core statements only, and
# importing sqlalchemy.orm would add about a tenth of a second to every command's start.

NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_name)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

metadata = MetaData(naming_convention=NAMING)

ID = BigInteger().with_variant(Integer(), "sqlite")
"""Every id column and every column holding an id (experiments, runs, genomes, lineages,
failures; the foreign keys, parent ids, best genome ids): 64 bits. A run may hold more than
2^31 genomes within the limits (10^7 generations of 10^4), and ids from users reach queries
(`evoplat show 3000000000`). SQLite's INTEGER is 64-bit already, and must stay exactly INTEGER
there: an ``INTEGER PRIMARY KEY`` is the rowid (migration 0002); a BIGINT one would not be
assigned ids. Postgres columns became BIGINT in migration 0004."""


def _required(name: str, *args: Any, **kwargs: Any) -> Column[Any]:
    """A NOT NULL column (what an ORM ``Mapped[int]`` declares)."""
    return Column(name, *args, nullable=False, **kwargs)


def _optional(name: str, *args: Any) -> Column[Any]:
    """A nullable column (``Mapped[int | None]``)."""
    return Column(name, *args, nullable=True)


experiments = Table(
    "experiments",
    metadata,
    _required("id", ID, primary_key=True, autoincrement=True),
    _required("name", String(200), unique=True),
    _required("spec", Text),
    _optional("job_file", Text),
    _required("code_version", String(100)),
    _required("seed", BigInteger),
    _required("created_at", Double),
)

runs = Table(
    "runs",
    metadata,
    _required("id", ID, primary_key=True, autoincrement=True),
    _required("experiment_id", ID, ForeignKey("experiments.id")),
    _required("point_index", Integer),
    _required("replicate", Integer),
    _required("seed", BigInteger),
    _required("params", Text),
    _required("point", Text),
    _required("status", String(16)),
    _optional("generation", Integer),
    _required("generations", Integer),
    _optional("lease_owner", String(200)),
    _optional("lease_expires_at", Double),
    _optional("heartbeat_at", Double),
    _optional("started_at", Double),
    _optional("finished_at", Double),
    _optional("error", Text),
    _required("created_at", Double),
    CheckConstraint(
        "status IN ('queued', 'running', 'interrupted', 'finished', 'failed')", name="status"
    ),
    Index("ix_runs_experiment_id", "experiment_id"),
    Index("ix_runs_status", "status"),
)

genomes = Table(
    "genomes",
    metadata,
    _required("run_id", ID, ForeignKey("runs.id"), primary_key=True),
    _required("genome_id", ID, primary_key=True, autoincrement=False),
    _required("local_id", BigInteger),
    _optional("parent_id", ID),
    _optional("lineage_id", ID),
    _required("birth_generation", Integer),
    _required("operator", String(64)),
    _required("data", LargeBinary),
    _required("metrics", Text),
)

generations = Table(
    "generations",
    metadata,
    _required("run_id", ID, ForeignKey("runs.id"), primary_key=True),
    _required("generation", Integer, primary_key=True, autoincrement=False),
    _required("population_size", Integer),
    _required("front_size", Integer),
    _required("children", Integer),
    _required("best_genome_id", ID),
    _required("summary", Text),
    _required("population", Text),
    _required("front", Text),
    _required("recorded_at", Double),
)
"""One row per generation. ``population`` and ``front`` are JSON arrays of genome ids in
population order and front order; the views ``population`` and ``fronts`` (made by the
migration) expand them into one row per member for SQL queries."""

checkpoints = Table(
    "checkpoints",
    metadata,
    _required("run_id", ID, ForeignKey("runs.id"), primary_key=True),
    _required("generation", Integer),
    _required("state", Text),
)
"""The latest checkpoint of each run (written with the generation it belongs to)."""

lineages = Table(
    "lineages",
    metadata,
    _required("run_id", ID, ForeignKey("runs.id"), primary_key=True),
    _required("lineage_id", ID, primary_key=True, autoincrement=False),
    _required("born_generation", Integer),
    _optional("ended_generation", Integer),
    _optional("parent_lineage_id", ID),
    _required("origin", String(64)),
    _required("data", Text),
)
"""The lineages of runs whose algorithm keeps them (scaffolding meta-evolution): written
when a lineage is born and again when it is discarded, in that generation's transaction.
``data`` is JSON (e.g. ``{"coefficients": [...]}``)."""

failures = Table(
    "evaluation_failures",
    metadata,
    _required("id", ID, primary_key=True, autoincrement=True),
    _required("run_id", ID, ForeignKey("runs.id")),
    _optional("generation", Integer),
    _optional("genome_id", ID),
    _required("attempt", Integer),
    _required("worker", Text),
    _required("error", Text),
    _required("created_at", Double),
    Index("ix_evaluation_failures_run_id", "run_id"),
)
