"""``evoplat export`` when things go wrong (issue 10, items 4 and 13): killed at any moment,
onto a full disk, into a folder it may not write in.

The export is written into a hidden folder beside ``--out`` and switched into place with one
rename, so ``--out`` always holds one whole export, and what a killed export left is removed by
the next one. Every test runs the real ``evoplat export`` console script:

- killed with SIGKILL from outside, once it has stopped itself at a chosen point
  (``EVOPLAT_CRASH_AT=export-table:N:stop``: the N-th of its six files is complete in the new
  folder; ``export-switched:1:stop``: the new folder is in place, the earlier one not yet
  removed), on SQLite and Postgres;
- onto a real full disk: a small tmpfs mounted in a private mount namespace (``unshare -m``);
- into a folder it may not write in: mode 555, the export run as ``nobody`` (``setpriv``),
  since root may write anywhere.
"""

from __future__ import annotations

import ast
import csv
import fcntl
import hashlib
import os
import pty
import re
import select
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
import tempfile
import termios
import time
from collections.abc import Iterator, Sequence
from contextlib import closing
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from evoplat.cli import _swap

from conftest import write_job
from console_script import Outcome, assert_one_error_line, evoplat_command, evoplat_exe
from sample_jobs import tiny_job
from unprivileged import other_user

pytestmark = pytest.mark.slow

TINY_JOB = tiny_job(population=8)
TABLES = ("runs", "generations", "genomes", "population", "fronts", "lineages")
FILES = sorted(f"{table}.parquet" for table in TABLES)
WRITTEN_ORDER = [f"{table}.parquet" for table in TABLES]
Contents = dict[str, tuple[str, int, int]]


def record(db: str, folder: Path) -> str:
    """``db`` with two finished experiments, ``tiny`` and ``other`` (another seed)."""
    job = write_job(folder, TINY_JOB)
    for extra in ([], ["--name", "other", "--set", "experiment.seed=4"]):
        done = subprocess.run(
            [evoplat_exe(), "run", str(job), "--db", db, "--inline", "-q", *extra],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
    return db


@pytest.fixture(scope="module")
def sqlite_db(tmp_path_factory: pytest.TempPathFactory) -> str:
    folder = tmp_path_factory.mktemp("recorded")
    return record(f"sqlite:///{folder / 'runs.db'}", folder)


@pytest.fixture(scope="module")
def made(sqlite_db: str, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An export of each experiment of ``sqlite_db``, made once, to copy or compare with."""
    folder = tmp_path_factory.mktemp("exports")
    for name in ("tiny", "other"):
        exported(sqlite_db, folder / name, name)
    return {name: folder / name for name in ("tiny", "other")}


def copied(export_dir: Path, out: Path) -> Contents:
    """A copy of an export at ``out``, as that export would have left it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(export_dir, out)
    return contents(out)


def export(
    db: str,
    out: Path,
    name: str = "tiny",
    *,
    user: list[str] | None = None,
    extra: Sequence[str] = (),
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*evoplat_command(user or ()), "export", name, "--out", str(out), "--db", db, *extra],
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip


def exported(db: str, out: Path, name: str = "tiny") -> Contents:
    done = export(db, out, name)
    assert done.returncode == 0, done.stderr
    return contents(out)


def contents(folder: Path) -> Contents:
    """Each file's digest, inode and modification time: an unchanged folder keeps all three."""
    found = {}
    for path in sorted(folder.iterdir()):
        info = path.stat()
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        found[path.name] = (digest, info.st_ino, info.st_mtime_ns)
    return found


def digests(found: Contents) -> dict[str, str]:
    return {name: digest for name, (digest, _, _) in found.items()}


def hidden(parent: Path) -> list[Path]:
    """The hidden folders of exports in ``parent``."""
    return sorted(p for p in parent.iterdir() if p.name.startswith(_swap.PREFIX))


def stopped_export(db: str, out: Path, point: str, name: str = "tiny") -> subprocess.Popen[str]:
    """An ``evoplat export`` that has stopped itself (SIGSTOP) at crash point ``point``."""
    env = {**os.environ, "EVOPLAT_CRASH_AT": f"{point}:stop"}
    proc = subprocess.Popen(
        [evoplat_exe(), "export", name, "--out", str(out), "--db", db],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        pid, status = os.waitpid(proc.pid, os.WUNTRACED | os.WNOHANG)
        if pid:
            assert os.WIFSTOPPED(status), f"the export ended before {point}: status {status}"
            return proc
        time.sleep(0.02)
    proc.kill()
    raise AssertionError(f"the export did not reach {point} in 120 s")


def kill(proc: subprocess.Popen[str]) -> None:
    proc.kill()
    assert proc.wait(timeout=60) == -signal.SIGKILL


POINTS = ["export-table:1", "export-table:3", "export-table:6", "export-switched:1"]


def check_killed_export(db: str, tmp_path: Path, point: str, made: dict[str, Path]) -> None:
    """Kill an export into a folder that holds another experiment's export at ``point``; the
    folder holds one whole export all the time, and the next export leaves nothing else."""
    new = digests(contents(made["tiny"]))
    out = tmp_path / "results" / "tiny"
    earlier = copied(made["other"], out)
    assert digests(earlier) != new  # a mix of the two would show

    proc = stopped_export(db, out, point)
    for moment in ("stopped", "killed"):
        (beside,) = hidden(out.parent)
        if point.startswith("export-table"):
            written = int(point.rsplit(":", 1)[1])
            assert contents(out) == earlier, moment  # untouched: same bytes, inodes, times
            assert sorted(p.name for p in beside.iterdir()) == sorted(WRITTEN_ORDER[:written])
        else:
            assert digests(contents(out)) == new, moment  # the new export, whole
            assert contents(beside) == earlier, moment  # the earlier one, not yet removed
        if moment == "stopped":
            kill(proc)

    # A killed export's folder is its writer's no longer: the next export removes it.
    assert digests(exported(db, out)) == new
    assert hidden(out.parent) == [] and sorted(os.listdir(out)) == FILES
    assert sorted(os.listdir(out.parent)) == ["tiny"]


@pytest.mark.crash
@pytest.mark.parametrize("point", POINTS)
def test_a_killed_export_leaves_one_whole_export_and_the_next_one_cleans_up(
    sqlite_db: str, made: dict[str, Path], tmp_path: Path, point: str
) -> None:
    check_killed_export(sqlite_db, tmp_path, point, made)


@pytest.mark.crash
@pytest.mark.postgres
@pytest.mark.parametrize("point", ["export-table:3", "export-switched:1"])
def test_a_killed_export_on_postgres(postgres_url: str, tmp_path: Path, point: str) -> None:
    db = record(postgres_url, tmp_path)
    made = {name: tmp_path / "made" / name for name in ("tiny", "other")}
    for name, folder in made.items():
        exported(db, folder, name)
    check_killed_export(db, tmp_path, point, made)


def test_an_export_in_progress_is_not_taken_for_a_leftover(
    sqlite_db: str, made: dict[str, Path], tmp_path: Path
) -> None:
    """Another export into the same parent folder leaves a live export's folder alone."""
    reference = digests(contents(made["tiny"]))
    parent = tmp_path / "results"
    proc = stopped_export(sqlite_db, parent / "a", "export-table:2")
    try:
        (beside,) = hidden(parent)
        inside = contents(beside)
        assert digests(exported(sqlite_db, parent / "b")) == reference
        assert hidden(parent) == [beside] and contents(beside) == inside
    finally:
        proc.send_signal(signal.SIGCONT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert digests(contents(parent / "a")) == reference
    assert sorted(os.listdir(parent)) == ["a", "b"]


def test_a_folder_holding_other_files_is_refused(
    sqlite_db: str, made: dict[str, Path], tmp_path: Path
) -> None:
    """An export replaces its folder whole, so a folder with files no export wrote is refused,
    with one line and exit status 2, before anything is written; the leftovers of an export of
    an older evoplat (a hidden folder inside ``--out``) are an export's and are removed."""
    out = tmp_path / "results" / "tiny"
    earlier = copied(made["other"], out)
    (out / "notes.txt").write_text("mine")
    done = export(sqlite_db, out)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"error: --out {out}: holds files that no export wrote")
    assert '"notes.txt"' in done.stderr
    assert contents(out) == {**earlier, "notes.txt": contents(out)["notes.txt"]}
    assert hidden(out.parent) == []

    (out / "notes.txt").unlink()
    old_leftover = out / ".evoplat-export-k2j4_x9a"  # as tempfile.mkdtemp named it
    old_leftover.mkdir()
    (old_leftover / "runs.parquet.part0").write_bytes(b"half")
    exported(sqlite_db, out)
    assert sorted(os.listdir(out)) == FILES and hidden(out.parent) == []


def test_where_folders_cannot_be_swapped_the_earlier_one_is_renamed_aside(
    tmp_path: Path,
) -> None:
    """Without ``RENAME_EXCHANGE`` (another OS, NFS) the earlier folder is renamed aside, under
    a name the next export removes once this process is gone, then the new one into place."""
    target = tmp_path / "out"
    target.mkdir()
    (target / "runs.csv").write_text("earlier")
    new = _swap.make_beside(target)
    (new / "runs.csv").write_text("new")
    aside = _swap.switch(new, target, swap=lambda _a, _b: False)
    assert aside is not None and aside.parent == tmp_path and not new.exists()
    assert (target / "runs.csv").read_text() == "new"
    assert (aside / "runs.csv").read_text() == "earlier"
    assert not _swap.writer_is_gone(aside.name)  # this process's own


def test_exchange_swaps_two_folders_in_one_rename(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "x").write_text("a")
    (b / "x").write_text("b")
    if not _swap.exchange(a, b):
        pytest.skip("this system or file system has no RENAME_EXCHANGE")
    assert (a / "x").read_text() == "b" and (b / "x").read_text() == "a"


# -- a full disk -------------------------------------------------------------------------------


def pages(found: Contents, folder: Path) -> int:
    return sum(-(-(folder / name).stat().st_size // 4096) for name in found)


@pytest.fixture
def tmpfs(tmp_path: Path) -> Path:
    """A folder on which a test can mount a tmpfs inside ``unshare -m``."""
    disk = tmp_path / "disk"
    disk.mkdir()
    probe = subprocess.run(
        ["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=4k tmpfs '{disk}'"],
        capture_output=True, text=True,
    )  # fmt: skip
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a private mount namespace: {probe.stderr.strip()}")
    return disk


FULL_DISK = """
set -eu
mount -t tmpfs -o "size=$SIZE" tmpfs "$DISK"
mkdir "$DISK/results"
if [ -n "$EARLIER" ]; then cp -a "$EARLIER" "$DISK/results/tiny"; fi
if [ "$FILL" = yes ]; then dd if=/dev/zero of="$DISK/filler" bs=4096 2>/dev/null || true; fi
set +e
"$EVOPLAT" export tiny --out "$DISK/results/tiny" --db "$DB" >"$REPORT/stdout" 2>"$REPORT/stderr"
echo $? >"$REPORT/rc"
cp -a "$DISK/results" "$REPORT/after"
"""


@pytest.mark.parametrize("case", ["room for part of it", "full, no earlier export"])
def test_an_export_onto_a_full_disk_is_one_line_and_keeps_the_earlier_export(
    sqlite_db: str, made: dict[str, Path], tmp_path: Path, tmpfs: Path, case: str
) -> None:
    new = contents(made["tiny"])
    report = tmp_path / "report"
    report.mkdir()
    env = {**os.environ, "DISK": str(tmpfs), "DB": sqlite_db, "EVOPLAT": evoplat_exe()}
    env["REPORT"] = str(report)
    if case == "room for part of it":  # the earlier export and half of the new one fit
        earlier_dir = made["other"]
        earlier = contents(earlier_dir)
        room = pages(earlier, earlier_dir) + pages(new, made["tiny"]) // 2
        env |= {"EARLIER": str(earlier_dir), "SIZE": str(room * 4096), "FILL": "no"}
    else:
        env |= {"EARLIER": "", "SIZE": "1m", "FILL": "yes"}
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", FULL_DISK], env=env, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr

    stderr = (report / "stderr").read_text()
    assert (report / "rc").read_text().strip() == "1", stderr
    assert (report / "stdout").read_text() == ""
    assert stderr.count("\n") == 1 and "unexpected" not in stderr, stderr
    out = tmpfs / "results" / "tiny"
    assert stderr.startswith(f"error: --out {out}: cannot write the export in {out.parent} ")
    assert "(No space left on device)" in stderr
    after = report / "after"
    if case == "room for part of it":
        assert "the export that was there is unchanged" in stderr
        assert sorted(os.listdir(after)) == ["tiny"]  # no hidden folder left
        assert digests(contents(after / "tiny")) == digests(earlier)
    else:
        assert "nothing was left there" in stderr
        assert os.listdir(after) == []


# -- a folder it may not write in --------------------------------------------------------------


@pytest.fixture
def shared(sqlite_db: str, made: dict[str, Path]) -> Iterator[tuple[Path, str, list[str]]]:
    """A folder ``locked`` (mode 555) in a folder that user ``nobody`` can reach, a copy of
    the database that ``nobody`` may read, and the command prefix that runs as ``nobody``
    (none when the tests do not run as root, which the mode stops anyway)."""
    user = list(other_user())
    top = Path(tempfile.mkdtemp(prefix="evoplat-export-test-"))
    try:
        top.chmod(0o755)
        (top / "db").mkdir()
        copy = top / "db" / "runs.db"
        source = sqlite_db.removeprefix("sqlite:///")
        with closing(sqlite3.connect(source)) as src, closing(sqlite3.connect(copy)) as dst:
            src.backup(dst)
        if user:
            for path in (top / "db", copy):
                shutil.chown(path, "nobody", "nogroup")
        (top / "locked").mkdir()
        copied(made["other"], top / "locked" / "tiny")
        yield top, f"sqlite:///{copy}", user
    finally:
        (top / "locked").chmod(0o755)
        shutil.rmtree(top)


def test_an_export_into_a_folder_it_may_not_write_in_is_one_line(
    shared: tuple[Path, str, list[str]],
) -> None:
    """An earlier export in a folder it may not write in cannot be replaced: exit status 1
    (the ``--out`` folder is there; what it would be replaced with cannot be written)."""
    top, db, user = shared
    out = top / "locked" / "tiny"
    earlier = contents(top / "locked" / "tiny")
    (top / "locked").chmod(0o555)
    before = sorted(os.listdir(top / "locked"))

    done = export(db, out, user=user)
    assert done.returncode == 1 and done.stdout == "", done.stderr
    assert done.stderr.count("\n") == 1 and "unexpected" not in done.stderr, done.stderr
    locked = top / "locked"
    assert done.stderr.startswith(f"error: --out {out}: cannot write the export in {locked} ")
    assert "(Permission denied)" in done.stderr
    assert sorted(os.listdir(top / "locked")) == before
    assert contents(top / "locked" / "tiny") == earlier
    assert "the export that was there is unchanged" in done.stderr


# -- an --out folder that cannot be made (issue 13) --------------------------------------------


@pytest.mark.parametrize(
    ("where", "folder"),
    [("locked/new", "locked/new"), ("locked/deep/er/out", "locked/deep"), ("/", "/")],
)
def test_an_out_folder_it_may_not_create_is_one_line(
    shared: tuple[Path, str, list[str]], where: str, folder: str
) -> None:
    """A new ``--out`` in a folder it may not write in, or below one, is an ``--out`` to
    correct: one line naming the folder that cannot be made, exit status 2, nothing made."""
    top, db, user = shared
    if where == "/":  # --out /nonexistent/dir/x
        missing = Path("/") / f"evoplat-export-test-{os.getpid()}-{time.monotonic_ns()}"
        out, made_first = missing / "dir" / "x", missing
    else:
        out, made_first = top / where, top / folder
    (top / "locked").chmod(0o555)
    before = sorted(os.listdir(top / "locked"))

    done = export(db, out, user=user)
    outcome = Outcome(done.returncode, done.stdout, done.stderr)
    assert_one_error_line(
        outcome,
        2,
        f"error: --out {out}: cannot create the folder {made_first}: Permission denied",
        "give another --out",
    )
    assert sorted(os.listdir(top / "locked")) == before
    assert not made_first.exists()


@pytest.mark.parametrize("where", ["file/x", "file/x/y"])
def test_an_out_folder_under_a_file_is_one_line(sqlite_db: str, tmp_path: Path, where: str) -> None:
    top = tmp_path.resolve()
    (top / "file").write_text("mine")
    out = top / where
    done = export(sqlite_db, out)
    outcome = Outcome(done.returncode, done.stdout, done.stderr)
    assert_one_error_line(
        outcome,
        2,
        f"error: --out {out}: cannot create the folder {top / 'file' / 'x'}: "
        f"{top / 'file'} is a file, not a folder; give another --out",
    )
    assert sorted(os.listdir(top)) == ["file"] and (top / "file").read_text() == "mine"


# -- progress (issue 13) -----------------------------------------------------------------------

PROGRESS_LINE = re.compile(r"export: (\w+) ([\d,]+)/([\d,]+) rows")


def summary(stdout: str) -> dict[str, int]:
    """The rows of each table, as the export's summary on stdout says."""
    found = re.findall(r"^  (\w+)\.\w+: (\d+) rows$", stdout, flags=re.MULTILINE)
    return {table: int(rows) for table, rows in found}


def test_off_a_terminal_progress_is_a_plain_line_every_few_seconds(
    sqlite_db: str, tmp_path: Path
) -> None:
    """Each line says a table's rows written of its rows; each table that had a line gets a
    last one with all of them. Lines are written $EVOPLAT_PROGRESS_SECONDS apart: none in an
    hour, some with a microsecond; ``--quiet`` writes none."""
    often = {**os.environ, "EVOPLAT_PROGRESS_SECONDS": "0.000001"}
    done = export(sqlite_db, tmp_path / "often", env=often)
    assert done.returncode == 0, done.stderr
    counts = summary(done.stdout)
    assert list(counts) == list(TABLES)
    order: list[str] = []
    last: dict[str, int] = {}
    for line in done.stderr.splitlines():
        match = PROGRESS_LINE.fullmatch(line)
        assert match, line
        table, written, total = (
            match[1],
            int(match[2].replace(",", "")),
            int(match[3].replace(",", "")),
        )
        assert total == counts[table] and 0 < written <= total, line
        assert written >= last.get(table, 0), line
        order.append(table)
        last[table] = written
    assert order == sorted(order, key=TABLES.index), "one table after another, in their order"
    assert last == {table: rows for table, rows in counts.items() if rows}

    for args, env in (((), {**os.environ, "EVOPLAT_PROGRESS_SECONDS": "3600"}), (("-q",), often)):
        quiet = export(sqlite_db, tmp_path / "quiet", extra=args, env=env)
        assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
        assert summary(quiet.stdout) == counts


def test_a_progress_interval_that_is_not_a_number_is_a_warning(
    sqlite_db: str, tmp_path: Path
) -> None:
    """As for the driver's progress: a display setting is not worth refusing the export."""
    env = {**os.environ, "EVOPLAT_PROGRESS_SECONDS": "soon"}
    done = export(sqlite_db, tmp_path / "out", env=env)
    assert done.returncode == 0, done.stderr
    first = done.stderr.splitlines()[0]
    assert first.startswith("warning: EVOPLAT_PROGRESS_SECONDS must be a positive number")
    assert (tmp_path / "out" / "runs.parquet").exists()


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def on_a_terminal(argv: list[str]) -> tuple[int, str, str]:
    """Run ``argv`` with stderr on a pseudo-terminal (200 columns); its exit status, stdout,
    and the text the terminal was sent (without escape sequences)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 200, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("TTY_COMPATIBLE", "TTY_INTERACTIVE")}
    env |= {"TERM": "xterm-256color", "COLUMNS": "200"}
    proc = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, env=env
    )
    os.close(slave)
    shown = bytearray()
    deadline = time.monotonic() + 300
    try:
        while True:
            ready, _, _ = select.select([master], [], [], max(0.0, deadline - time.monotonic()))
            assert ready, "the command did not finish in 300 s"
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the command's end of the terminal is closed
                break
            if not data:
                break
            shown += data
    finally:
        os.close(master)
        if proc.poll() is None and time.monotonic() > deadline:
            proc.kill()
    assert proc.stdout is not None
    stdout = proc.stdout.read().decode()
    code = proc.wait(timeout=60)
    return code, stdout, ANSI.sub("", shown.decode(errors="replace"))


def test_on_a_terminal_progress_is_a_bar_per_table(sqlite_db: str, tmp_path: Path) -> None:
    base = [evoplat_exe(), "export", "tiny", "--db", sqlite_db]
    code, stdout, shown = on_a_terminal([*base, "--out", str(tmp_path / "bars")])
    assert code == 0, shown
    counts = summary(stdout)
    assert list(counts) == list(TABLES)
    for table, rows in counts.items():
        assert re.search(rf"{table} +\S+ {rows:,}/{rows:,} rows", shown), (table, shown)
    assert "export:" not in shown  # bars, not lines

    code, stdout, shown = on_a_terminal([*base, "--out", str(tmp_path / "quiet"), "--quiet"])
    assert code == 0 and shown == "" and summary(stdout) == counts


# -- --tables (issue 13) -----------------------------------------------------------------------


def test_tables_writes_only_the_tables_named(
    sqlite_db: str, made: dict[str, Path], tmp_path: Path
) -> None:
    """Comma-separated or repeated, in any order: the files are those of a whole export, and
    the folder is still replaced whole (an earlier export's other files are gone)."""
    out = tmp_path / "results" / "tiny"
    copied(made["tiny"], out)
    extra = ["--tables", "fronts, runs", "--tables", "generations", "--tables", "runs"]
    done = export(sqlite_db, out, extra=extra)
    assert done.returncode == 0, done.stderr
    chosen = ["runs.parquet", "generations.parquet", "fronts.parquet"]
    assert sorted(os.listdir(out)) == sorted(chosen) and hidden(out.parent) == []
    whole = digests(contents(made["tiny"]))
    assert digests(contents(out)) == {name: whole[name] for name in chosen}
    assert list(summary(done.stdout)) == ["runs", "generations", "fronts"]

    done = export(sqlite_db, out, extra=["--tables", "genomes", "--format", "csv"])
    assert done.returncode == 0, done.stderr
    assert os.listdir(out) == ["genomes.csv"]


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("runs,generatons", ['unknown table "generatons" (did you mean generations?)']),
        ("Fronts", ['unknown table "Fronts" (did you mean fronts?)']),
        ("metrics", ['unknown table "metrics"; the tables']),
        (" , ", ["give at least one table"]),
    ],
)
def test_an_unknown_table_is_one_line_naming_the_tables(
    sqlite_db: str, tmp_path: Path, value: str, says: list[str]
) -> None:
    done = export(sqlite_db, tmp_path / "deep" / "out", extra=["--tables", value])
    outcome = Outcome(done.returncode, done.stdout, done.stderr)
    listed = "the tables: runs, generations, genomes, population, fronts, lineages"
    line = assert_one_error_line(outcome, 2, "error: --tables: ", *says, listed)
    assert line.endswith(listed)
    assert os.listdir(tmp_path) == []


# -- times (issue 13) --------------------------------------------------------------------------

ISO_UTC = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}\+00:00")
EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def micros(seconds: float) -> int:
    return round(seconds * 1_000_000)


def test_times_are_iso_8601_text_in_csv_and_timestamps_in_parquet(
    sqlite_db: str, tmp_path: Path
) -> None:
    """``started_at`` and ``finished_at`` (seconds since the epoch in the store) are ISO 8601
    in UTC with the offset in CSV, and ``timestamp[us, tz=UTC]`` in Parquet, to the
    microsecond."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from evoplat.analysis import runs_frame

    stored = runs_frame(sqlite_db, "tiny")
    for fmt in ("parquet", "csv"):
        done = export(sqlite_db, tmp_path / fmt, extra=["--tables", "runs", "--format", fmt])
        assert done.returncode == 0, done.stderr
    data = pq.read_table(tmp_path / "parquet" / "runs.parquet")
    frame = pd.read_parquet(tmp_path / "parquet" / "runs.parquet")
    with (tmp_path / "csv" / "runs.csv").open(newline="", encoding="utf-8") as handle:
        text = list(csv.DictReader(handle))
    assert len(text) == len(stored) == data.num_rows
    for name in ("started_at", "finished_at"):
        assert data.schema.field(name).type == pa.timestamp("us", tz="UTC")
        assert str(frame[name].dtype) == "datetime64[us, UTC]"
        want = [micros(x) for x in stored[name]]
        got = [(t - EPOCH) // timedelta(microseconds=1) for t in data.column(name).to_pylist()]
        assert got == want
        assert all(ISO_UTC.fullmatch(row[name]) for row in text), [r[name] for r in text]
        assert [micros(datetime.fromisoformat(row[name]).timestamp()) for row in text] == want
        assert [datetime.fromisoformat(row[name]) for row in text] == [
            EPOCH + timedelta(microseconds=us) for us in want
        ]


def test_times_not_yet_set_are_empty(tmp_path: Path) -> None:
    """A queued run has no start or finish time: null in Parquet (still a timestamp column),
    an empty field in CSV."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    db = f"sqlite:///{tmp_path / 'queued.db'}"
    job = write_job(tmp_path, TINY_JOB)
    queued = subprocess.run(
        [evoplat_exe(), "submit", str(job), "--db", db], capture_output=True, text=True, timeout=300
    )
    assert queued.returncode == 0, queued.stderr
    for fmt in ("parquet", "csv"):
        done = export(db, tmp_path / fmt, extra=["--format", fmt])
        assert done.returncode == 0, done.stderr
        assert summary(done.stdout) == {t: 2 if t == "runs" else 0 for t in TABLES}
    data = pq.read_table(tmp_path / "parquet" / "runs.parquet")
    with (tmp_path / "csv" / "runs.csv").open(newline="", encoding="utf-8") as handle:
        text = list(csv.DictReader(handle))
    for name in ("started_at", "finished_at"):
        assert data.schema.field(name).type == pa.timestamp("us", tz="UTC")
        assert data.column(name).to_pylist() == [None, None]
        assert [row[name] for row in text] == ["", ""]


# -- start-up ----------------------------------------------------------------------------------

LIGHT = ("typer", "rich", "evoplat.cli._common", "evoplat.errors", "evoplat._shell")


def test_the_export_module_imports_only_what_the_cli_starts_with() -> None:
    """pandas, pyarrow, the store, the analysis and :mod:`evoplat.cli._swap` (psutil) are
    imported inside the functions that use them, so ``evoplat --help`` does not pay for them."""
    from evoplat.cli import _export

    tree = ast.parse(Path(_export.__file__).read_text(encoding="utf-8"))
    imported = []
    for node in tree.body:  # an `if TYPE_CHECKING:` block is not a statement of this level
        if isinstance(node, ast.Import):
            imported += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.module is not None and node.level == 0
            imported.append(node.module)
    heavy = [
        name
        for name in imported
        if name.split(".")[0] not in sys.stdlib_module_names
        and not any(name == light or name.startswith(light + ".") for light in LIGHT)
    ]
    assert heavy == []
    assert "typer" in imported and "evoplat.cli._common" in imported
