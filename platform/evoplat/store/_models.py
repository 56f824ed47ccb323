"""ORM models: private to the SQL store. The schema itself comes only from Alembic migrations;
``tests/store/test_migrations.py`` checks that these models and the migrations agree.

JSON values are stored as text written by :mod:`json` (exact float round trip on every
backend); genomes as the family's compact bytes; population and front membership as JSON
arrays in the generation's row (one row per generation instead of one per member: recording is
the driver's hot path), expanded by the views ``population`` and ``fronts``. Times are UNIX
seconds (float) from the writer's clock.
"""

from __future__ import annotations

from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    Double,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_name)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class Experiment(Base):
    __tablename__ = "experiments"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    spec: Mapped[str] = mapped_column(Text)
    job_file: Mapped[str | None] = mapped_column(Text)
    code_version: Mapped[str] = mapped_column(String(100))
    seed: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[float] = mapped_column(Double)


class Run(Base):
    __tablename__ = "runs"
    __table_args__ = (
        CheckConstraint(
            "status IN ('queued', 'running', 'interrupted', 'finished', 'failed')",
            name="status",
        ),
        Index("ix_runs_experiment_id", "experiment_id"),
        Index("ix_runs_status", "status"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"))
    point_index: Mapped[int] = mapped_column(Integer)
    replicate: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(BigInteger)
    params: Mapped[str] = mapped_column(Text)
    point: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(16))
    generation: Mapped[int | None] = mapped_column(Integer)
    generations: Mapped[int] = mapped_column(Integer)
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_expires_at: Mapped[float | None] = mapped_column(Double)
    heartbeat_at: Mapped[float | None] = mapped_column(Double)
    started_at: Mapped[float | None] = mapped_column(Double)
    finished_at: Mapped[float | None] = mapped_column(Double)
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[float] = mapped_column(Double)


class Genome(Base):
    __tablename__ = "genomes"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    genome_id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    local_id: Mapped[int] = mapped_column(BigInteger)
    parent_id: Mapped[int | None] = mapped_column(Integer)
    lineage_id: Mapped[int | None] = mapped_column(Integer)
    birth_generation: Mapped[int] = mapped_column(Integer)
    operator: Mapped[str] = mapped_column(String(64))
    data: Mapped[bytes] = mapped_column(LargeBinary)
    metrics: Mapped[str] = mapped_column(Text)


class Generation(Base):
    """One row per generation. ``population`` and ``front`` are JSON arrays of genome ids in
    population order and front order; the views ``population`` and ``fronts`` (made by the
    migration) expand them into one row per member for SQL queries."""

    __tablename__ = "generations"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    generation: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    population_size: Mapped[int] = mapped_column(Integer)
    front_size: Mapped[int] = mapped_column(Integer)
    children: Mapped[int] = mapped_column(Integer)
    best_genome_id: Mapped[int] = mapped_column(Integer)
    summary: Mapped[str] = mapped_column(Text)
    population: Mapped[str] = mapped_column(Text)
    front: Mapped[str] = mapped_column(Text)
    recorded_at: Mapped[float] = mapped_column(Double)


class CheckpointRow(Base):
    """The latest checkpoint of each run (written with the generation it belongs to)."""

    __tablename__ = "checkpoints"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    generation: Mapped[int] = mapped_column(Integer)
    state: Mapped[str] = mapped_column(Text)


class Lineage(Base):
    """The lineages of runs whose algorithm keeps them (scaffolding meta-evolution): written
    when a lineage is born and again when it is discarded, in that generation's transaction.
    ``data`` is JSON (e.g. ``{"coefficients": [...]}``)."""

    __tablename__ = "lineages"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    lineage_id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    born_generation: Mapped[int] = mapped_column(Integer)
    ended_generation: Mapped[int | None] = mapped_column(Integer)
    parent_lineage_id: Mapped[int | None] = mapped_column(Integer)
    origin: Mapped[str] = mapped_column(String(64))
    data: Mapped[str] = mapped_column(Text)


class EvaluationFailure(Base):
    __tablename__ = "evaluation_failures"
    __table_args__ = (Index("ix_evaluation_failures_run_id", "run_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    generation: Mapped[int | None] = mapped_column(Integer)
    genome_id: Mapped[int | None] = mapped_column(Integer)
    attempt: Mapped[int] = mapped_column(Integer)
    worker: Mapped[str] = mapped_column(Text)
    error: Mapped[str] = mapped_column(Text)
    created_at: Mapped[float] = mapped_column(Double)
