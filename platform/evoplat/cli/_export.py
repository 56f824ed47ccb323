"""``export``: an experiment's tables as Parquet or CSV files, one file per table.

While it writes, the export shows how many rows of each table it has written, on stderr: a bar
per table on a terminal; anywhere else (a log file, CI) one line every
:data:`DEFAULT_SECONDS` (``$EVOPLAT_PROGRESS_SECONDS``), ``export: genomes 200,000/800,000
rows``, and a last one for a table that had any; nothing with ``--quiet``.

pandas, pyarrow and the store are imported by the functions that use them, so that
``evoplat --help`` and the other commands start at once.
"""

from __future__ import annotations

import contextlib
import difflib
import errno
import itertools
import json
import os
import re
import shutil
import stat
import time
from collections.abc import Callable, Iterator, Sequence
from datetime import UTC, datetime, timedelta
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Annotated, NoReturn, cast

import typer

from evoplat.cli._common import (
    DbOption,
    QuietOption,
    cli_errors,
    err,
    fail,
    new_file,
    one_line,
    open_db,
    out,
    progress_seconds,
    replacing,
)
from evoplat.errors import CorruptRecordError, GenomeFormatError, InputError

if TYPE_CHECKING:
    import pandas as pd
    from rich.progress import Progress, TaskID

    from evoplat.records import RunRecord
    from evoplat.store import GenerationRow, SqlStore, StoreReader, TableName

TABLES = ("runs", "generations", "genomes", "population", "fronts", "lineages")
_RUNS_PER_CHUNK = 20
_EXPORT_FILE = re.compile(
    rf"^(\.)?({'|'.join(TABLES)})\.(parquet|csv)(\.part\d+)?(?(1)\.[0-9a-f]+\.tmp)$"
)
"""The files an export writes: its tables, and while it writes them, their parts and new files
(``.genomes.csv.part0.RANDOM.tmp``, see :func:`evoplat.cli._common.new_file`)."""

_TIMESTAMPS = {"runs": ("started_at", "finished_at")}
"""Columns that hold times (seconds since the epoch in the store), per table."""
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)

DEFAULT_SECONDS = 5.0
"""Seconds between progress lines when stderr is not a terminal."""
_COUNTED_ROWS = 4096
"""Progress is told of the rows read in batches of this many (a call per row would cost)."""

_NO_ROOM = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO}
"""Errors making a folder that are the disk's, not the ``--out`` given: exit status 1, as for
any write that fails, not 2."""


class Format(StrEnum):
    parquet = "parquet"
    csv = "csv"


TablesOption = Annotated[
    list[str] | None,
    typer.Option(
        "--tables",
        metavar="TABLE,...",
        help="Write only these tables, comma-separated or the option repeated "
        f"({', '.join(TABLES)}). Default: all of them.",
        show_default=False,
    ),
]


@cli_errors
def export(
    experiment: Annotated[str, typer.Argument(help="The experiment's name or id.")],
    out_dir: Annotated[Path, typer.Option("--out", help="Folder to write into (replaced whole).")],
    db: DbOption = None,
    fmt: Annotated[Format, typer.Option("--format", help="File format.")] = Format.parquet,
    tables: TablesOption = None,
    quiet: QuietOption = False,
) -> None:
    """Write an experiment's runs, generations, genomes, population, fronts and lineages,
    one Parquet or CSV file per table.

    The files are written into a new hidden folder beside --out, which then replaces the
    folder at --out whole, in one rename: --out holds the whole earlier export or the whole
    new one, whenever the export is killed or fails (a full disk, an earlier export in a
    folder it may not write in: one line, exit status 1). A folder that holds files no export
    wrote, or an --out that cannot be created, is refused (exit status 2) before anything is
    written. Progress goes to stderr: a bar per table on a terminal, else a line every 5
    seconds ($EVOPLAT_PROGRESS_SECONDS); none with --quiet.
    """
    chosen = chosen_tables(tables)
    progress = _Progress(enabled=not quiet)
    if out_dir.exists() and not out_dir.is_dir():
        raise fail(f"--out {out_dir}: exists and is not a directory")
    store = open_db(db, read_only=True)
    try:
        exp_name = store.experiment(experiment).name  # fails before anything is created
        target = out_dir.absolute()
        try:
            target = out_dir.resolve()  # a symbolic link keeps pointing at the new export
            had_export = _check_replaceable(out_dir, target)
            existed = target.is_dir()
            created = _make_parents(out_dir, target)  # made by this export, deepest first
        except OSError as exc:
            raise _cannot_write(out_dir, target, exc, "nothing was changed") from None
    except BaseException:
        store.close()
        raise
    done = False
    try:
        counts = _write_export(store, experiment, out_dir, target, existed, fmt, chosen, progress)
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
    for table in chosen:
        out.print(f"  {table}.{fmt.value}: {counts[table]} rows", markup=False)


def chosen_tables(values: Sequence[str] | None) -> tuple[str, ...]:
    """The tables ``--tables`` names (comma-separated, or the option repeated), in the order
    an export writes them; all of them without the option.

    Raises:
        InputError: a name that is not a table's, or no name at all.
    """
    if values is None:
        return TABLES
    names = [name.strip() for value in values for name in value.split(",")]
    listed = f"the tables: {', '.join(TABLES)}"
    for name in names:
        if name and name not in TABLES:
            likely = difflib.get_close_matches(name.lower(), TABLES, n=1, cutoff=0.6)
            hint = f" (did you mean {likely[0]}?)" if likely else ""
            raise InputError(f"--tables: unknown table {json.dumps(name)}{hint}; {listed}")
    wanted = set(names)
    if not wanted - {""}:
        raise InputError(f"--tables: give at least one table; {listed}")
    return tuple(table for table in TABLES if table in wanted)


def _is_export_file(name: str) -> bool:
    """Whether an export writes files of this name (either format, part files included)."""
    return _EXPORT_FILE.match(name) is not None


def _check_replaceable(out_dir: Path, target: Path) -> bool:
    """Refuse a folder that holds anything an export did not write: it is replaced whole.
    Returns whether it holds an earlier export."""
    from evoplat.cli import _swap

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


def _make_parents(out_dir: Path, target: Path) -> list[Path]:
    """Make the folders above ``target`` that are missing; returns them, deepest first.

    One that cannot be made (a file in the way, a folder this user may not write in, a
    read-only file system) is one line, exit status 2, and nothing is left made; an
    :class:`OSError` of a full disk is raised as it is.
    """
    made: list[Path] = []
    for folder in reversed(target.parents):  # from the top down
        if folder.is_dir():
            continue
        try:
            folder.mkdir()
        except FileExistsError:
            if folder.is_dir():  # made meanwhile by someone else
                continue
            _remove_made(made)
            raise _cannot_create(out_dir, target, folder, None) from None
        except OSError as exc:
            _remove_made(made)
            if exc.errno in _NO_ROOM:
                raise
            raise _cannot_create(out_dir, target, folder, exc) from None
        made.append(folder)
    return made[::-1]


def _remove_made(made: list[Path]) -> None:
    for folder in reversed(made):
        with contextlib.suppress(OSError):
            folder.rmdir()


def _cannot_create(out_dir: Path, target: Path, folder: Path, exc: OSError | None) -> typer.Exit:
    """One line, exit status 2: ``folder`` (``target`` or above it) cannot be made, and why."""
    blocker = next(
        (p for p in reversed([folder, *folder.parents]) if p.exists() and not p.is_dir()), None
    )
    if blocker is not None:
        folder = next(p for p in [target, *target.parents] if p.parent == blocker)
        reason = (
            f"{blocker} is a file, not a folder"
            if blocker.is_file()
            else f"{blocker} is not a folder"
        )
    elif exc is not None and exc.errno:
        reason = os.strerror(exc.errno)
    else:
        reason = one_line(str(exc)) if exc is not None else "it exists and is not a folder"
    return fail(f"--out {out_dir}: cannot create the folder {folder}: {reason}; give another --out")


def _write_export(
    store: SqlStore,
    experiment: str,
    out_dir: Path,
    target: Path,
    existed: bool,
    fmt: Format,
    chosen: Sequence[str],
    progress: _Progress,
) -> dict[str, int]:
    """Write the export beside ``target`` and switch it into place; the number of rows of each
    table."""
    from evoplat._faults import crash_point
    from evoplat.analysis import selected_runs
    from evoplat.cli import _swap

    _swap.remove_stale(target.parent, _is_export_file)
    try:
        new = _swap.make_beside(target)
    except OSError as exc:
        if existed or exc.errno in _NO_ROOM:
            raise
        raise _cannot_create(out_dir, target, target, exc) from None
    try:
        # Only this user may add files while they are written, whatever the mode of --out
        # (which the folder gets when it is switched into place).
        mode = stat.S_IMODE(new.stat().st_mode)
        new.chmod(0o700)
        counts = {}
        with store.snapshot() as reader, progress:
            runs = selected_runs(reader, experiment, None)
            run_ids = [r.id for r in runs]
            for table in chosen:
                if progress.enabled:
                    name = cast("TableName", table)
                    total = len(runs) if table == "runs" else reader.row_count(name, run_ids)
                    progress.start(table, total)
                path = new / f"{table}.{fmt.value}"
                try:
                    counts[table] = _write_table(reader, table, runs, path, fmt, progress.advance)
                except GenomeFormatError as exc:
                    _raise_corrupt_genome(reader, runs, store.url, exc)
                progress.finish()
                crash_point("export-table")
        new.chmod(mode)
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
    from evoplat.cli import _swap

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
    from evoplat.families import decode_stored
    from evoplat.jobs import ResolvedRun
    from evoplat.store import TABLE_COLUMNS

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


class _Progress:
    """Rows of the table being written, on stderr (see the module docstring)."""

    def __init__(self, *, enabled: bool) -> None:
        self.enabled = enabled
        self._seconds = progress_seconds(DEFAULT_SECONDS) if enabled else DEFAULT_SECONDS
        self._bars: Progress | None = None
        if enabled and err.is_terminal:
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bars = Progress(
                TextColumn("{task.description:<11}"),
                BarColumn(),
                TextColumn("{task.fields[rows]}"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=err,
                transient=True,
            )
        self._task: TaskID | None = None
        self._table, self._done, self._total = "", 0, 0
        self._last = time.monotonic()
        self._shown = False  # a line of this table was written

    def __enter__(self) -> _Progress:
        if self._bars is not None:
            self._bars.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bars is not None:
            self._bars.stop()

    def start(self, table: str, total: int) -> None:
        """A table of ``total`` rows is being written."""
        self._table, self._done, self._total, self._shown = table, 0, total, False
        if self._bars is not None:
            self._task = self._bars.add_task(table, total=total, rows=self._rows())

    def advance(self, rows: int) -> None:
        """``rows`` more rows of the table were read to be written."""
        if not self.enabled:
            return
        self._done += rows
        if self._bars is not None and self._task is not None:
            self._bars.update(self._task, completed=self._done, rows=self._rows())
            return
        now = time.monotonic()
        if now - self._last >= self._seconds:
            self._last, self._shown = now, True
            err.print(f"export: {self._table} {self._rows()}", markup=False)

    def finish(self) -> None:
        """The table is written."""
        if self._bars is not None and self._task is not None:
            self._bars.update(self._task, completed=self._total, rows=self._rows())
        elif self._shown:
            err.print(f"export: {self._table} {self._rows()}", markup=False)

    def _rows(self) -> str:
        return f"{self._done:,}/{self._total:,} rows"


class _CountingReader:
    """A reader that tells ``advance`` how many rows its :meth:`rows` has given (the
    analysis functions' reading), a batch at a time; everything else is ``reader``'s."""

    def __init__(self, reader: StoreReader, advance: Callable[[int], None]) -> None:
        self._reader = reader
        self._advance = advance

    def rows(self, table: TableName, run_ids: Sequence[int]) -> Iterator[tuple[object, ...]]:
        source = self._reader.rows(table, run_ids)
        while batch := list(itertools.islice(source, _COUNTED_ROWS)):
            self._advance(len(batch))
            yield from batch

    def generation_rows(self, run_ids: Sequence[int]) -> Iterator[GenerationRow]:
        for row in self.rows("generations", run_ids):
            yield cast("GenerationRow", row)

    def __getattr__(self, name: str) -> object:
        return getattr(self._reader, name)


def _frames(
    reader: StoreReader, table: str, runs: list[RunRecord], advance: Callable[[int], None]
) -> Iterator[pd.DataFrame]:
    import pandas as pd

    from evoplat.analysis import generations_table, genomes_table, lineages_table, runs_table
    from evoplat.store import TABLE_COLUMNS

    if table == "runs":
        frame = runs_table(runs)
        advance(len(frame))
        yield frame
        return
    counted = cast("StoreReader", _CountingReader(reader, advance))
    for start in range(0, max(1, len(runs)), _RUNS_PER_CHUNK):
        part = runs[start : start + _RUNS_PER_CHUNK]
        if table == "generations":
            yield generations_table(counted, [r.id for r in part])
        elif table == "genomes":
            yield genomes_table(counted, part, decode=True)
        elif table == "lineages":
            yield lineages_table(counted, [r.id for r in part])
        else:
            rows = list(counted.rows(cast("TableName", table), [r.id for r in part]))
            yield pd.DataFrame(rows, columns=list(TABLE_COLUMNS[table]))


def _with_times(frame: pd.DataFrame, table: str, fmt: Format) -> pd.DataFrame:
    """``frame`` with its times (seconds since the epoch) as ISO 8601 text in UTC (CSV:
    ``2026-12-18T09:53:58.123456+00:00``) or as timestamps in microseconds, UTC (Parquet)."""
    import numpy as np
    import pandas as pd

    for name in _TIMESTAMPS.get(table, ()):
        if name not in frame.columns:
            continue
        micros = [None if pd.isna(v) else round(float(v) * 1_000_000) for v in frame[name]]
        if fmt is Format.csv:
            text = [
                None
                if us is None
                else (_EPOCH + timedelta(microseconds=us)).isoformat(timespec="microseconds")
                for us in micros
            ]
            frame[name] = pd.Series(text, index=frame.index, dtype=object)
        else:
            nat = np.iinfo(np.int64).min  # numpy's NaT
            raw = np.array([nat if us is None else us for us in micros], dtype=np.int64)
            stamps = pd.Series(raw.view("datetime64[us]"), index=frame.index)
            frame[name] = stamps.dt.tz_localize("UTC")
    return frame


def _write_table(
    reader: StoreReader,
    table: str,
    runs: list[RunRecord],
    path: Path,
    fmt: Format,
    advance: Callable[[int], None],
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
        for i, frame in enumerate(_frames(reader, table, runs, advance)):
            frame = _with_times(frame, table, fmt)
            fd, part = new_file(path.parent, f"{path.name}.part{i}")
            parts.append((part, [str(c) for c in frame.columns], len(frame)))
            if fmt is Format.csv:
                with os.fdopen(fd, "w", encoding="utf-8", newline="") as text:
                    frame.to_csv(text, index=False)
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq

                with os.fdopen(fd, "wb") as data:
                    pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), data)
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
    import pandas as pd

    columns = list(dict.fromkeys(c for _, cols, _ in parts for c in cols))
    with replacing(path) as out_file:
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
    with replacing(path, binary=True) as handle, pq.ParquetWriter(handle, schema) as writer:
        for part in parts:
            data = pq.read_table(part).replace_schema_metadata(None)
            for name in schema.names:
                if name not in data.column_names:
                    data = data.append_column(
                        schema.field(name), pa.nulls(len(data), schema.field(name).type)
                    )
            writer.write_table(data.select(schema.names).cast(schema))
