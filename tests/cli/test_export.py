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

import hashlib
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import pytest

from evoplat.cli import _swap

from conftest import write_job
from sample_jobs import tiny_job

pytestmark = pytest.mark.slow

TINY_JOB = tiny_job(population=8)
TABLES = ("runs", "generations", "genomes", "population", "fronts", "lineages")
FILES = sorted(f"{table}.parquet" for table in TABLES)
WRITTEN_ORDER = [f"{table}.parquet" for table in TABLES]
Contents = dict[str, tuple[str, int, int]]


def evoplat() -> str:
    path = shutil.which("evoplat", path=str(Path(sys.executable).parent))
    assert path, "the evoplat console script is not installed in this environment"
    return path


def record(db: str, folder: Path) -> str:
    """``db`` with two finished experiments, ``tiny`` and ``other`` (another seed)."""
    job = write_job(folder, TINY_JOB)
    for extra in ([], ["--name", "other", "--set", "experiment.seed=4"]):
        done = subprocess.run(
            [evoplat(), "run", str(job), "--db", db, "--inline", "-q", *extra],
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
    db: str, out: Path, name: str = "tiny", *, user: list[str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*(user or []), evoplat(), "export", name, "--out", str(out), "--db", db],
        capture_output=True, text=True, timeout=300,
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
        [evoplat(), "export", name, "--out", str(out), "--db", db],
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
    env = {**os.environ, "DISK": str(tmpfs), "DB": sqlite_db, "EVOPLAT": evoplat()}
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
    user: list[str] = []
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root ignores a folder's mode, and setpriv is missing to run as nobody")
        user = ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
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


@pytest.mark.parametrize("where", ["locked/tiny", "locked/new", "locked/deep/er/out"])
def test_an_export_into_a_folder_it_may_not_write_in_is_one_line(
    shared: tuple[Path, str, list[str]], where: str
) -> None:
    top, db, user = shared
    out = top / where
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
    kept = "the export that was there is unchanged" if where == "locked/tiny" else "nothing was"
    assert kept in done.stderr
