"""Run databases as pandas DataFrames.

Every function takes a store (or a database URL / SQLite path, opened read-only for the call)
and reads in one snapshot, so a frame never mixes generations that were being written. The
column names are the export's (``evoplat export``): see docs/user-guide.md.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, cast

import pandas as pd

from evoplat.errors import NotFoundError
from evoplat.jobs import ResolvedRun
from evoplat.records import ExperimentRecord, RunRecord
from evoplat.store import TABLE_COLUMNS, Store, StoreReader, is_row_id, loads, open_store

Source = Store | str | None
"""A store, a database URL, a SQLite file path, or ``None`` for the default database."""

ExperimentRef = str | int | ExperimentRecord


@contextmanager
def _reader(source: Source) -> Iterator[StoreReader]:
    if isinstance(source, Store):
        with source.snapshot() as reader:
            yield reader
        return
    store = open_store(source, read_only=True)
    try:
        with store.snapshot() as reader:
            yield reader
    finally:
        store.close()


def _experiment(reader: StoreReader, experiment: ExperimentRef) -> ExperimentRecord:
    if isinstance(experiment, ExperimentRecord):
        return experiment
    return reader.experiment(experiment)


def selected_runs(
    reader: StoreReader, experiment: ExperimentRef, runs: Sequence[int] | None
) -> list[RunRecord]:
    exp = _experiment(reader, experiment)
    if runs is None:
        return reader.runs(exp.id)
    wanted = set(runs)
    # Only the runs asked for are read: the dashboard's page of 500 of 50,000 runs.
    ids = sorted(i for i in wanted if is_row_id(i))
    found = [r for at in range(0, len(ids), 500) for r in reader.runs_by_ids(ids[at : at + 500])]
    chosen = [r for r in found if r.experiment_id == exp.id]
    missing = wanted - {r.id for r in chosen}
    if missing:
        raise NotFoundError(f"experiment {exp.name} has no run {min(missing)}")
    return chosen


def flatten(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"family": {"segments": 3}}`` -> ``{"family.segments": 3}`` (lists as JSON text)."""
    flat: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        elif isinstance(value, list):
            flat[name] = json.dumps(value)
        else:
            flat[name] = value
    return flat


def runs_frame(source: Source, experiment: ExperimentRef) -> pd.DataFrame:
    """One row per run: id, status, progress, seed, and one column per parameter (dotted)."""
    with _reader(source) as reader:
        records = selected_runs(reader, experiment, None)
    return runs_table(records)


def runs_table(records: Sequence[RunRecord]) -> pd.DataFrame:
    rows = []
    for r in records:
        row: dict[str, Any] = {
            "run_id": r.id,
            "experiment": r.experiment,
            "point_index": r.point_index,
            "replicate": r.replicate,
            "seed": r.seed,
            "status": r.status,
            "generation": r.generation,
            "generations": r.generations,
            "started_at": r.started_at,
            "finished_at": r.finished_at,
            "error": r.error,
        }
        row.update(flatten(r.params))
        rows.append(row)
    return pd.DataFrame(rows)


def generations_frame(
    source: Source,
    experiment: ExperimentRef,
    runs: Sequence[int] | None = None,
    *,
    every: int = 1,
) -> pd.DataFrame:
    """One row per (run, generation): sizes, best genome, and every summary number
    (``best_error``, ``mu_l1``, ``mu_hamming``, ...).

    ``every`` > 1 keeps every ``every``-th generation and each run's last one (chosen in SQL:
    a quick look at a big sweep).
    """
    with _reader(source) as reader:
        run_ids = [r.id for r in selected_runs(reader, experiment, runs)]
        return generations_table(reader, run_ids, every=every)


def generations_table(
    reader: StoreReader, run_ids: Sequence[int], *, every: int = 1
) -> pd.DataFrame:
    cols = TABLE_COLUMNS["generations"]
    rows = []
    source = (
        reader.generation_rows(run_ids)
        if every <= 1
        else reader.sampled_generation_rows(run_ids, every)
    )
    for row in source:
        item = dict(zip(cols, row, strict=True))
        summary = loads(cast(str, item.pop("summary"))) or {}
        item.update(summary)
        rows.append(item)
    frame = pd.DataFrame(rows)
    if frame.empty:
        frame = pd.DataFrame(columns=[c for c in cols if c != "summary"])
    return frame


def genomes_frame(
    source: Source,
    experiment: ExperimentRef,
    runs: Sequence[int] | None = None,
    *,
    decode: bool = True,
) -> pd.DataFrame:
    """One row per genome: provenance, every metric, and ``genome`` (the family's JSON form,
    as text) when ``decode``."""
    with _reader(source) as reader:
        selected = selected_runs(reader, experiment, runs)
        return genomes_table(reader, selected, decode=decode)


def genomes_table(
    reader: StoreReader, selected: Sequence[RunRecord], *, decode: bool
) -> pd.DataFrame:
    cols = TABLE_COLUMNS["genomes"]
    rows = []
    for run in selected:
        resolved = ResolvedRun.of(run) if decode else None
        family = resolved.family if resolved else None
        fparams = resolved.family_params if resolved else None
        for row in reader.rows("genomes", [run.id]):
            item = dict(zip(cols, row, strict=True))
            data = cast(bytes, item.pop("data"))
            item.update(loads(cast(str, item.pop("metrics"))))
            if family is not None and fparams is not None:
                genome = family.decode(bytes(data), fparams)
                item["genome"] = json.dumps(family.to_json(genome, fparams), separators=(",", ":"))
            rows.append(item)
    frame = pd.DataFrame(rows)
    if frame.empty:
        frame = pd.DataFrame(columns=[c for c in cols if c not in ("data", "metrics")])
    return frame


def final_fronts_frame(
    source: Source, experiment: ExperimentRef, runs: Sequence[int] | None = None
) -> pd.DataFrame:
    """The Pareto front of each run's last recorded generation: one row per member with
    ``run_id``, ``generation``, ``genome_id``, ``position`` and every metric."""
    with _reader(source) as reader:
        run_ids = [r.id for r in selected_runs(reader, experiment, runs)]
        return final_fronts_table(reader, run_ids)


def final_fronts_table(reader: StoreReader, run_ids: Sequence[int]) -> pd.DataFrame:
    rows: list[dict[str, Any]] = []
    for run_id, (generation, front) in sorted(reader.last_fronts(run_ids).items()):
        for position, g in enumerate(reader.genomes(run_id, front)):
            rows.append(
                {
                    "run_id": run_id,
                    "generation": generation,
                    "genome_id": g.genome_id,
                    "position": position,
                    **g.metrics,
                }
            )
    return pd.DataFrame(rows, columns=None if rows else ["run_id", "generation", "genome_id"])


def population_frame(
    source: Source, experiment: ExperimentRef, runs: Sequence[int] | None = None
) -> pd.DataFrame:
    """One row per population member per generation (``position`` = population order,
    ``in_front`` = Pareto-front membership)."""
    return _table_frame(source, experiment, runs, "population")


def fronts_frame(
    source: Source, experiment: ExperimentRef, runs: Sequence[int] | None = None
) -> pd.DataFrame:
    """One row per front member per generation (``position`` = order within the front,
    ``population_position`` = place in the population)."""
    return _table_frame(source, experiment, runs, "fronts")


def failures_frame(
    source: Source, experiment: ExperimentRef, runs: Sequence[int] | None = None
) -> pd.DataFrame:
    """Failed evaluation attempts: run, generation, genome, attempt, worker, error."""
    return _table_frame(source, experiment, runs, "failures")


def lineages_frame(
    source: Source, experiment: ExperimentRef, runs: Sequence[int] | None = None
) -> pd.DataFrame:
    """The lineages of runs whose algorithm keeps them (``scaffolding-lineages``): run,
    lineage, born and ended generation, parent lineage, origin, and the lineage's values
    (``coefficient_0`` ... for the scaffolding coefficients). Empty for other algorithms."""
    with _reader(source) as reader:
        run_ids = [r.id for r in selected_runs(reader, experiment, runs)]
        return lineages_table(reader, run_ids)


def lineages_table(reader: StoreReader, run_ids: Sequence[int]) -> pd.DataFrame:
    columns = [c for c in TABLE_COLUMNS["lineages"] if c != "data"]
    rows = []
    for row in reader.rows("lineages", run_ids):
        record = dict(zip(TABLE_COLUMNS["lineages"], row, strict=True))
        data = json.loads(str(record.pop("data")))
        for key, value in data.items():
            if isinstance(value, list):
                record.update({f"{key.rstrip('s')}_{i}": v for i, v in enumerate(value)})
            else:
                record[key] = value
        rows.append(record)
    frame = pd.DataFrame(rows, columns=None if rows else columns)
    for name in ("ended_generation", "parent_lineage_id"):
        if name in frame:
            frame[name] = frame[name].astype("Int64")
    return frame


def _table_frame(
    source: Source, experiment: ExperimentRef, runs: Sequence[int] | None, table: Any
) -> pd.DataFrame:
    with _reader(source) as reader:
        run_ids = [r.id for r in selected_runs(reader, experiment, runs)]
        return pd.DataFrame(list(reader.rows(table, run_ids)), columns=list(TABLE_COLUMNS[table]))


def ancestry_frame(source: Source, run_id: int, genome_id: int) -> pd.DataFrame:
    """A genome and all its ancestors, child first (one recursive SQL query)."""
    with _reader(source) as reader:
        run = reader.run(run_id)
        records = reader.ancestry(run_id, genome_id)
    resolved = ResolvedRun.of(run)
    family, fparams = resolved.family, resolved.family_params
    rows = []
    for depth, g in enumerate(records):
        row: dict[str, Any] = {
            "depth": depth,
            "run_id": run_id,
            "genome_id": g.genome_id,
            "local_id": g.local_id,
            "parent_id": g.parent_id,
            "lineage_id": g.lineage_id,
            "birth_generation": g.birth_generation,
            "operator": g.operator,
        }
        row.update(g.metrics)
        row["genome"] = json.dumps(
            family.to_json(family.decode(g.data, fparams), fparams), separators=(",", ":")
        )
        rows.append(row)
    return pd.DataFrame(rows)
