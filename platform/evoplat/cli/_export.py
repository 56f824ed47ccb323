"""``export``: an experiment's tables as Parquet or CSV files, one file per table."""

from __future__ import annotations

import shutil
import tempfile
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import pandas as pd
import typer

from evoplat.analysis._frames import (
    _generations_frame,
    _genomes_frame,
    _runs_frame,
    _selected_runs,
)
from evoplat.cli._common import DbOption, cli_errors, fail, open_db, out
from evoplat.store import TABLE_COLUMNS, StoreReader

TABLES = ("runs", "generations", "genomes", "population", "fronts")
_RUNS_PER_CHUNK = 20


class Format(StrEnum):
    parquet = "parquet"
    csv = "csv"


@cli_errors
def export(
    experiment: Annotated[str, typer.Argument(help="The experiment's name or id.")],
    out_dir: Annotated[Path, typer.Option("--out", help="Directory to write the files into.")],
    db: DbOption = None,
    fmt: Annotated[Format, typer.Option("--format", help="File format.")] = Format.parquet,
) -> None:
    """Write runs, generations, genomes, population and fronts of an experiment.

    Files are written to a temporary directory next to the target and moved into place only
    when all are complete, so a failed export leaves nothing half-written.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise fail(f"--out {out_dir}: exists and is not a directory")
    store = open_db(db, initialize=False)
    try:
        exp_name = store.experiment(experiment).name  # fails before anything is created
        out_dir.mkdir(parents=True, exist_ok=True)
    except BaseException:
        store.close()
        raise
    tmp = Path(tempfile.mkdtemp(prefix=".evoplat-export-", dir=out_dir))
    try:
        with store.snapshot() as reader:
            runs = _selected_runs(reader, experiment, None)
            counts = {}
            for table in TABLES:
                path = tmp / f"{table}.{fmt.value}"
                counts[table] = _write_table(reader, table, runs, path, fmt)
        for table in TABLES:
            name = f"{table}.{fmt.value}"
            (tmp / name).replace(out_dir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        store.close()
    out.print(f'exported experiment "{exp_name}" to {out_dir}/:', markup=False)
    for table in TABLES:
        out.print(f"  {table}.{fmt.value}: {counts[table]} rows", markup=False)


def _frames(reader: StoreReader, table: str, runs: list) -> object:  # type: ignore[type-arg]
    if table == "runs":
        yield _runs_frame(runs)
        return
    for start in range(0, max(1, len(runs)), _RUNS_PER_CHUNK):
        part = runs[start : start + _RUNS_PER_CHUNK]
        if table == "generations":
            yield _generations_frame(reader, [r.id for r in part])
        elif table == "genomes":
            yield _genomes_frame(reader, part, decode=True)
        else:
            rows = list(reader.rows(table, [r.id for r in part]))  # type: ignore[arg-type]
            yield pd.DataFrame(rows, columns=list(TABLE_COLUMNS[table]))


def _write_table(reader: StoreReader, table: str, runs: list, path: Path, fmt: Format) -> int:  # type: ignore[type-arg]
    total = 0
    writer = None
    first = True
    try:
        for frame in _frames(reader, table, runs):  # type: ignore[attr-defined]
            assert isinstance(frame, pd.DataFrame)
            total += len(frame)
            if fmt is Format.csv:
                frame.to_csv(path, mode="w" if first else "a", header=first, index=False)
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq

                arrow = pa.Table.from_pandas(frame, preserve_index=False)
                if writer is None:
                    writer = pq.ParquetWriter(path, arrow.schema)
                elif arrow.schema != writer.schema:
                    arrow = arrow.cast(writer.schema)
                writer.write_table(arrow)
            first = False
    finally:
        if writer is not None:
            writer.close()
    if first:  # no frame at all
        pd.DataFrame().to_csv(
            path, index=False
        ) if fmt is Format.csv else pd.DataFrame().to_parquet(path)
    return total
