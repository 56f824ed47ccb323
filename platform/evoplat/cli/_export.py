"""``export``: an experiment's tables as Parquet or CSV files, one file per table."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from collections.abc import Iterator
from enum import StrEnum
from pathlib import Path
from typing import Annotated, NoReturn, cast

import pandas as pd
import typer

from evoplat._faults import crash_point
from evoplat.analysis import (
    generations_table,
    genomes_table,
    lineages_table,
    runs_table,
    selected_runs,
)
from evoplat.cli import _swap
from evoplat.cli._common import DbOption, cli_errors, fail, one_line, open_db, out
from evoplat.errors import CorruptRecordError, GenomeFormatError, InputError
from evoplat.families import decode_stored
from evoplat.jobs import ResolvedRun
from evoplat.records import RunRecord
from evoplat.store import TABLE_COLUMNS, SqlStore, StoreReader, TableName

TABLES = ("runs", "generations", "genomes", "population", "fronts", "lineages")
_RUNS_PER_CHUNK = 20
_EXPORT_FILE = re.compile(rf"^({'|'.join(TABLES)})\.(parquet|csv)(\.part\d+)?$")


class Format(StrEnum):
    parquet = "parquet"
    csv = "csv"


@cli_errors
def export(
    experiment: Annotated[str, typer.Argument(help="The experiment's name or id.")],
    out_dir: Annotated[Path, typer.Option("--out", help="Folder to write into (replaced whole).")],
    db: DbOption = None,
    fmt: Annotated[Format, typer.Option("--format", help="File format.")] = Format.parquet,
) -> None:
    """Write runs, generations, genomes, population, fronts and lineages of an experiment.

    The files are written into a new hidden folder beside ``--out``, which then replaces the
    folder at ``--out`` whole, in one rename (:mod:`evoplat.cli._swap`). So ``--out`` holds
    either the whole earlier export or the whole new one, whenever the export is killed or
    fails (a full disk, a folder it may not write in: one line, exit status 1); a folder that
    holds files no export wrote is refused (exit status 2) before anything is written.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise fail(f"--out {out_dir}: exists and is not a directory")
    store = open_db(db, read_only=True)
    try:
        exp_name = store.experiment(experiment).name  # fails before anything is created
        target = out_dir.absolute()
        try:
            target = out_dir.resolve()  # a symbolic link keeps pointing at the new export
            had_export = _check_replaceable(out_dir, target)
        except OSError as exc:
            raise _cannot_write(out_dir, target, exc, "nothing was changed") from None
    except BaseException:
        store.close()
        raise
    created = [p for p in target.parents if not p.exists()]  # made by this export
    done = False
    try:
        counts = _write_export(store, experiment, target, fmt)
        done = True
    except OSError as exc:
        kept = "the export that was there is unchanged" if had_export else "nothing was left there"
        raise _cannot_write(out_dir, target, exc, kept) from None
    finally:
        store.close()
        if not done:  # a failed export leaves no directory it made
            for made in created:
                with contextlib.suppress(OSError):
                    made.rmdir()
    out.print(f'exported experiment "{exp_name}" to {out_dir}/:', markup=False)
    for table in TABLES:
        out.print(f"  {table}.{fmt.value}: {counts[table]} rows", markup=False)


def _is_export_file(name: str) -> bool:
    """Whether an export writes files of this name (either format, part files included)."""
    return _EXPORT_FILE.match(name) is not None


def _check_replaceable(out_dir: Path, target: Path) -> bool:
    """Refuse a folder that holds anything an export did not write: it is replaced whole.
    Returns whether it holds an earlier export."""
    if not target.is_dir() or not any(target.iterdir()):
        return False
    foreign = _swap.foreign_entries(target, _is_export_file)
    if foreign:
        shown = ", ".join(json.dumps(name, ensure_ascii=False) for name in foreign[:3])
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise InputError(
            f"--out {out_dir}: holds files that no export wrote ({shown}{more}); an export "
            "replaces its folder whole, so give a new or empty folder, or one an earlier "
            "export wrote"
        )
    return True


def _write_export(store: SqlStore, experiment: str, target: Path, fmt: Format) -> dict[str, int]:
    """Write the export beside ``target`` and switch it into place; the number of rows of each
    table."""
    target.parent.mkdir(parents=True, exist_ok=True)
    _swap.remove_stale(target.parent, _is_export_file)
    new = _swap.make_beside(target)
    try:
        counts = {}
        with store.snapshot() as reader:
            runs = selected_runs(reader, experiment, None)
            for table in TABLES:
                path = new / f"{table}.{fmt.value}"
                try:
                    counts[table] = _write_table(reader, table, runs, path, fmt)
                except GenomeFormatError as exc:
                    _raise_corrupt_genome(reader, runs, store.url, exc)
                crash_point("export-table")
        _swap.sync_folder(new)
        earlier = _swap.switch(new, target)
    except BaseException:
        _swap.remove_folder(new, _is_export_file)
        raise
    crash_point("export-switched")
    with contextlib.suppress(OSError):  # the export is in place; a later one cleans up
        _swap.sync_parent(target)
        if earlier is not None:
            _swap.remove_folder(earlier, _is_export_file)
    return counts


def _cannot_write(out_dir: Path, target: Path, exc: OSError, kept: str) -> typer.Exit:
    """One line for a file-system error: where, why, and what ``--out`` holds now (``kept``)."""
    reason = os.strerror(exc.errno) if exc.errno else one_line(str(exc)) or type(exc).__name__
    where = Path(exc.filename).parent if isinstance(exc.filename, str) else target.parent
    if where.name.startswith(_swap.PREFIX) or where == target:
        where = target.parent  # the hidden folder beside --out, not a name to show
    return fail(f"--out {out_dir}: cannot write the export in {where} ({reason}); {kept}", 1)


def _raise_corrupt_genome(
    reader: StoreReader,
    runs: list[RunRecord],
    url: str,
    exc: GenomeFormatError,
) -> NoReturn:
    """Name the run and genome whose stored bytes do not decode (``exc`` says why)."""
    columns = TABLE_COLUMNS["genomes"]
    data_at, id_at = columns.index("data"), columns.index("genome_id")
    for run in runs:
        resolved = ResolvedRun.of(run)
        family, fparams = resolved.family, resolved.family_params
        for row in reader.rows("genomes", [run.id]):
            decode_stored(
                family,
                bytes(cast(bytes, row[data_at])),
                fparams,
                url=url,
                run_id=run.id,
                genome_id=int(cast(int, row[id_at])),
            )
    raise CorruptRecordError(
        f"database {url}: a stored genome cannot be decoded ({exc}); the database was changed "
        "outside evoplat"
    ) from None


def _frames(reader: StoreReader, table: str, runs: list[RunRecord]) -> Iterator[pd.DataFrame]:
    if table == "runs":
        yield runs_table(runs)
        return
    for start in range(0, max(1, len(runs)), _RUNS_PER_CHUNK):
        part = runs[start : start + _RUNS_PER_CHUNK]
        if table == "generations":
            yield generations_table(reader, [r.id for r in part])
        elif table == "genomes":
            yield genomes_table(reader, part, decode=True)
        elif table == "lineages":
            yield lineages_table(reader, [r.id for r in part])
        else:
            rows = list(reader.rows(cast(TableName, table), [r.id for r in part]))
            yield pd.DataFrame(rows, columns=list(TABLE_COLUMNS[table]))


def _write_table(
    reader: StoreReader, table: str, runs: list[RunRecord], path: Path, fmt: Format
) -> int:
    """Write one table a chunk of runs at a time; returns the number of rows.

    The chunks need not agree. While a sweep is being worked, a chunk whose runs have recorded
    nothing yet has no summary or metric columns, and a column that is empty in one chunk has
    no type there (Parquet: null). So each chunk is written to a part file of its own, and the
    table is then put together from the parts with every column any chunk has (in the order
    they first appear; empty where a chunk has none) and, for Parquet, one type per column
    that holds every chunk's values.
    """
    parts: list[tuple[Path, list[str], int]] = []
    try:
        for i, frame in enumerate(_frames(reader, table, runs)):
            part = path.with_name(f"{path.name}.part{i}")
            if fmt is Format.csv:
                frame.to_csv(part, index=False)
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq

                pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), part)
            parts.append((part, [str(c) for c in frame.columns], len(frame)))
        if len(parts) == 1:
            parts[0][0].replace(path)
        elif fmt is Format.csv:
            _join_csv(parts, path)
        else:
            _join_parquet([part for part, _, _ in parts], path)
    finally:
        for part, _, _ in parts:
            part.unlink(missing_ok=True)
    return sum(rows for _, _, rows in parts)


def _join_csv(parts: list[tuple[Path, list[str], int]], path: Path) -> None:
    """One CSV file from part files with headers: the union of their columns; a part with
    exactly those columns is copied as it is, one with fewer is filled with empty fields."""
    columns = list(dict.fromkeys(c for _, cols, _ in parts for c in cols))
    with path.open("w", encoding="utf-8", newline="") as out_file:
        pd.DataFrame(columns=columns).to_csv(out_file, index=False)
        for part, cols, rows in parts:
            if rows == 0:
                continue
            if cols == columns:
                with part.open(encoding="utf-8", newline="") as part_file:
                    part_file.readline()  # its header
                    shutil.copyfileobj(part_file, out_file)
                continue
            text = pd.read_csv(part, dtype=str, keep_default_na=False, na_filter=False)
            text.reindex(columns=columns, fill_value="").to_csv(out_file, header=False, index=False)


def _join_parquet(parts: list[Path], path: Path) -> None:
    """One Parquet file from part files: the union of their columns, with types unified
    (null with anything, integers with floats), missing columns as nulls."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = pa.unify_schemas(
        [pq.read_schema(part).remove_metadata() for part in parts], promote_options="permissive"
    )
    with pq.ParquetWriter(path, schema) as writer:
        for part in parts:
            data = pq.read_table(part).replace_schema_metadata(None)
            for name in schema.names:
                if name not in data.column_names:
                    data = data.append_column(
                        schema.field(name), pa.nulls(len(data), schema.field(name).type)
                    )
            writer.write_table(data.select(schema.names).cast(schema))
