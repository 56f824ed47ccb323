"""Reading a run database in one transaction: records out of rows."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from sqlalchemy import BigInteger, Connection, Table, and_, bindparam, cast, func, select, text

from evoplat.errors import NotFoundError
from evoplat.records import Checkpoint, ExperimentRecord, GenomeRecord, RunRecord
from evoplat.store import _tables as tables
from evoplat.store._contract import (
    TABLE_COLUMNS,
    FrontRow,
    GenerationRow,
    PopulationRow,
    StatusTotals,
    StoreReader,
    TableName,
)
from evoplat.store._rows import (
    experiment_of_row,
    find_experiment,
    is_generation_number,
    is_row_id,
    loads,
    run_of_row,
)

_ROW_BATCH = 5000

_STREAMED: dict[str, tuple[Table, str]] = {
    "generations": (tables.generations, "generation"),
    "genomes": (tables.genomes, "genome_id"),
    "failures": (tables.failures, "id"),
    "lineages": (tables.lineages, "lineage_id"),
}
"""The tables :meth:`SnapshotReader.rows` reads as they are, and the column that orders each
run's rows (the columns are :data:`TABLE_COLUMNS`'s)."""


class SnapshotReader(StoreReader):
    """Reads on one open connection (one transaction)."""

    def __init__(self, conn: Connection):
        self._conn = conn

    def experiment(self, ref: str | int) -> ExperimentRecord:
        col = tables.experiments.c
        row = find_experiment(
            ref,
            lambda i: self._conn.execute(select(tables.experiments).where(col.id == i)).first(),
            lambda n: self._conn.execute(select(tables.experiments).where(col.name == n)).first(),
        )
        return self._experiment(row)

    def experiments(self) -> list[ExperimentRecord]:
        rows = self._conn.execute(
            select(tables.experiments).order_by(tables.experiments.c.id)
        ).all()
        return [self._experiment(r) for r in rows]

    def _experiment(self, row: Any) -> ExperimentRecord:
        counts = {
            status: n
            for status, n in self._conn.execute(
                select(tables.runs.c.status, func.count())
                .where(tables.runs.c.experiment_id == row.id)
                .group_by(tables.runs.c.status)
            )
        }
        return experiment_of_row(row._mapping, counts)

    def _run_query(self) -> Any:
        return (
            select(
                tables.runs,
                tables.experiments.c.name.label("experiment_name"),
                tables.generations.c.summary,
            )
            .join(tables.experiments, tables.experiments.c.id == tables.runs.c.experiment_id)
            .outerjoin(
                tables.generations,
                and_(
                    tables.generations.c.run_id == tables.runs.c.id,
                    tables.generations.c.generation == tables.runs.c.generation,
                ),
            )
            .order_by(tables.runs.c.id)
        )

    def runs(
        self, experiment_id: int | None = None, statuses: Sequence[str] | None = None
    ) -> list[RunRecord]:
        query = self._run_query()
        if experiment_id is not None:
            query = query.where(tables.runs.c.experiment_id == experiment_id)
        if statuses is not None:
            query = query.where(tables.runs.c.status.in_(list(statuses)))
        return [run_of_row(r._mapping) for r in self._conn.execute(query)]

    def run_totals(self, experiment_id: int) -> list[StatusTotals]:
        if not is_row_id(experiment_id):
            return []
        r = tables.runs.c
        last = func.coalesce(r.generation, -1)
        # (bigint: on Postgres the product of two integer columns would be an integer)
        weight = cast(r.id % 10007 + 1, BigInteger) * cast(last + 2, BigInteger)
        query = (
            select(
                r.status,
                func.count(),
                func.coalesce(func.sum(last + 1), 0),
                func.coalesce(func.sum(r.generations + 1), 0),
                func.coalesce(func.sum(weight), 0),
            )
            .where(r.experiment_id == experiment_id)
            .group_by(r.status)
            .order_by(r.status)
        )
        return [
            StatusTotals(str(status), int(n), int(done), int(total), int(fingerprint))
            for status, n, done, total, fingerprint in self._conn.execute(query)
        ]

    def run_page(self, experiment_id: int, offset: int, limit: int) -> list[RunRecord]:
        if not is_row_id(experiment_id) or limit <= 0:
            return []
        query = (
            self._run_query()
            .where(tables.runs.c.experiment_id == experiment_id)
            .offset(max(0, offset))
            .limit(limit)
        )
        return [run_of_row(row._mapping) for row in self._conn.execute(query)]

    def runs_by_ids(self, ids: Sequence[int]) -> list[RunRecord]:
        query = self._run_query().where(tables.runs.c.id.in_(list(ids)))
        return [run_of_row(r._mapping) for r in self._conn.execute(query)]

    def run(self, run_id: int) -> RunRecord:
        found = self.runs_by_ids([run_id]) if is_row_id(run_id) else []
        if not found:
            raise NotFoundError(f"no run {run_id} (see: evoplat status)")
        return found[0]

    def rows(self, table: TableName, run_ids: Sequence[int]) -> Iterator[tuple[object, ...]]:
        for run_id in run_ids:
            yield from self._rows_of_run(table, run_id)

    def sampled_generation_rows(
        self, run_ids: Sequence[int], every: int
    ) -> Iterator[GenerationRow]:
        g, r = tables.generations.c, tables.runs.c
        columns = [g[name] for name in TABLE_COLUMNS["generations"]]
        for run_id in run_ids:
            query = (
                select(*columns)
                .join_from(tables.generations, tables.runs, r.id == g.run_id)
                .where(
                    g.run_id == run_id,
                    (g.generation % max(1, every) == 0) | (g.generation == r.generation),
                )
                .order_by(g.generation)
            )
            for row in self._conn.execution_options(yield_per=_ROW_BATCH).execute(query):
                yield GenerationRow(*row)

    def members(self, run_id: int, generation: int) -> tuple[list[int], list[int], int]:
        g = tables.generations.c
        row = None
        if is_row_id(run_id) and is_generation_number(generation):
            query = select(g.population, g.front, g.best_genome_id).where(
                g.run_id == run_id, g.generation == generation
            )
            row = self._conn.execute(query).first()
        if row is None:
            raise NotFoundError(f"run {run_id} has no generation {generation}")
        population = [int(x) for x in loads(row.population)]
        return population, [int(x) for x in loads(row.front)], int(row.best_genome_id)

    def genome_count(self, run_ids: Sequence[int]) -> int:
        ids = [i for i in run_ids if is_row_id(i)]
        total = 0
        for start in range(0, len(ids), 500):
            query = select(func.count()).where(
                tables.genomes.c.run_id.in_(ids[start : start + 500])
            )
            total += int(self._conn.execute(query).scalar_one())
        return total

    def row_count(self, table: TableName, run_ids: Sequence[int]) -> int:
        counted: Any
        if table in ("population", "fronts"):
            g = tables.generations.c
            size = g.population_size if table == "population" else g.front_size
            source, counted = tables.generations, func.coalesce(func.sum(size), 0)
        elif table in _STREAMED:
            source, counted = _STREAMED[table][0], func.count()
        else:
            raise ValueError(f"unknown table {table!r}")
        ids = [i for i in run_ids if is_row_id(i)]
        total = 0
        for start in range(0, len(ids), 500):
            query = select(counted).where(source.c.run_id.in_(ids[start : start + 500]))
            total += int(self._conn.execute(query).scalar_one())
        return total

    def last_fronts(self, run_ids: Sequence[int]) -> dict[int, tuple[int, list[int]]]:
        g, r = tables.generations.c, tables.runs.c
        out: dict[int, tuple[int, list[int]]] = {}
        ids = [i for i in run_ids if is_row_id(i)]
        for start in range(0, len(ids), 500):
            query = (
                select(g.run_id, g.generation, g.front)
                .join_from(tables.generations, tables.runs, r.id == g.run_id)
                .where(g.run_id.in_(ids[start : start + 500]), g.generation == r.generation)
            )
            for run_id, generation, front in self._conn.execute(query):
                out[run_id] = (generation, [int(x) for x in loads(front)])
        return out

    def _rows_of_run(self, table: TableName, run_id: int) -> Iterator[tuple[object, ...]]:
        if table in ("population", "fronts"):
            yield from self._members_of_run(table, run_id)
            return
        if table not in _STREAMED:
            raise ValueError(f"unknown table {table!r}")
        source, order = _STREAMED[table]
        query = (
            select(*(source.c[name] for name in TABLE_COLUMNS[table]))
            .where(source.c.run_id == run_id)
            .order_by(source.c[order])
        )
        result = self._conn.execution_options(yield_per=_ROW_BATCH).execute(query)
        if table == "generations":
            for row in result:
                yield GenerationRow(*row)
            return
        for row in result:
            yield tuple(row)

    def _members_of_run(self, table: str, run_id: int) -> Iterator[tuple[object, ...]]:
        # The same rows as the ``population`` and ``fronts`` views (test_store checks that
        # they agree), expanded here because the views' correlated json_each is slower:
        # 641,600 members took 2.9 s through the SQLite view and 1.6 s here.
        c = tables.generations.c
        query = (
            select(c.generation, c.population, c.front)
            .where(c.run_id == run_id)
            .order_by(c.generation)
        )
        for generation, population_text, front_text in self._conn.execution_options(
            yield_per=_ROW_BATCH
        ).execute(query):
            population, front = loads(population_text), loads(front_text)
            if table == "population":
                in_front = set(front)
                for position, gid in enumerate(population):
                    yield PopulationRow(run_id, generation, position, gid, gid in in_front)
            else:
                where = {gid: i for i, gid in enumerate(population)}
                for position, gid in enumerate(front):
                    yield FrontRow(run_id, generation, position, where.get(gid), gid)

    def genomes(self, run_id: int, genome_ids: Sequence[int]) -> list[GenomeRecord]:
        if not genome_ids:
            return []
        c = tables.genomes.c
        found: dict[int, GenomeRecord] = {}
        wanted = list(dict.fromkeys(genome_ids))
        for start in range(0, len(wanted), 500):
            chunk = [g for g in wanted[start : start + 500] if is_row_id(g)]
            if not (chunk and is_row_id(run_id)):
                continue
            query = select(tables.genomes).where(c.run_id == run_id, c.genome_id.in_(chunk))
            for row in self._conn.execute(query):
                found[row.genome_id] = genome_of_row(row)
        missing = [g for g in wanted if g not in found]
        if missing:
            raise NotFoundError(f"run {run_id} has no genome {missing[0]}")
        return [found[g] for g in genome_ids]

    def ancestry(self, run_id: int, genome_id: int) -> list[GenomeRecord]:
        if not (is_row_id(run_id) and is_row_id(genome_id)):
            raise NotFoundError(f"run {run_id} has no genome {genome_id}")
        query = text(
            """
            WITH RECURSIVE lineage(run_id, genome_id, parent_id, depth) AS (
                SELECT run_id, genome_id, parent_id, 0 FROM genomes
                WHERE run_id = :run_id AND genome_id = :genome_id
                UNION ALL
                SELECT g.run_id, g.genome_id, g.parent_id, lineage.depth + 1
                FROM genomes g JOIN lineage
                  ON g.run_id = lineage.run_id AND g.genome_id = lineage.parent_id
            )
            SELECT g.* FROM lineage JOIN genomes g
              ON g.run_id = lineage.run_id AND g.genome_id = lineage.genome_id
            ORDER BY lineage.depth
            """
        ).bindparams(bindparam("run_id", run_id), bindparam("genome_id", genome_id))
        rows = self._conn.execute(query).all()
        if not rows:
            raise NotFoundError(f"run {run_id} has no genome {genome_id}")
        return [genome_of_row(r) for r in rows]

    def checkpoint(self, run_id: int) -> Checkpoint | None:
        row = self._conn.execute(
            select(tables.checkpoints).where(tables.checkpoints.c.run_id == run_id)
        ).first()
        if row is None:
            return None
        return Checkpoint(run_id=run_id, generation=row.generation, state=loads(row.state))


def genome_of_row(row: Any) -> GenomeRecord:
    return GenomeRecord(
        genome_id=row.genome_id,
        local_id=row.local_id,
        parent_id=row.parent_id,
        lineage_id=row.lineage_id,
        birth_generation=row.birth_generation,
        operator=row.operator,
        data=bytes(row.data),
        metrics=loads(row.metrics),
    )
