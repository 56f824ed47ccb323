"""Files that ``report``, ``replay`` and ``export`` write (issue 22, items 1 and 10).

- Nothing is ever written through a name someone else planted: a symbolic link at the old,
  predictable temporary name (``.OUT.PID.tmp``), or at a random name they guessed, is left
  alone, its target unchanged, and the file at ``--out`` is a regular file.
- The folder an export is written into is its user's alone while it is written.
- A page that cannot be written (a file-size limit, a full disk) is one line, exit status 1,
  and leaves nothing behind.

The pages are written by the real commands, in this process through typer's runner, or as the
installed console script where a process limit or a mount namespace is needed.
"""

from __future__ import annotations

import os
import resource
import signal
import stat
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import psutil
import pytest

from evoplat.cli import _common, _swap

from conftest import write_job
from console_script import Outcome, assert_one_error_line, cli, evoplat_exe
from sample_jobs import assembly_job, tiny_job
from waiting import wait_until

TABLES = ("runs", "generations", "genomes", "population", "fronts", "lineages")
VICTIM = "a file the command was not asked to write\n"
GUESS = "0123456789abcdef"
"""The random part of a temporary file's name that an attacker guessed."""

ASSEMBLY_JOB = assembly_job("tiny-assembly", generations=2)


def _recorded(folder: Path, job_text: str, *extra: str) -> str:
    db = str(folder / "runs.db")
    job = write_job(folder, job_text)
    code, _, err = cli("run", str(job), "--db", db, "--inline", "--quiet", *extra)
    assert code == 0, err
    return db


@pytest.fixture(scope="module")
def arrowbot_db(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A database with experiment ``tiny`` (two small Arrowbot runs)."""
    return _recorded(tmp_path_factory.mktemp("arrowbot"), tiny_job())


@pytest.fixture(scope="module")
def assembly_db(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A database with one tiny assembly run (20-step simulations), to replay."""
    return _recorded(tmp_path_factory.mktemp("assembly"), ASSEMBLY_JOB, "--set", "family.steps=20")


PageCommand = Callable[[Path], list[str]]


@pytest.fixture(params=["report", "replay"])
def page(request: pytest.FixtureRequest) -> PageCommand:
    """The arguments of a command that writes one HTML page at the path it is given."""
    if request.param == "report":
        db = str(request.getfixturevalue("arrowbot_db"))
        return lambda out: ["report", "tiny", "--out", str(out), "--db", db]
    db = str(request.getfixturevalue("assembly_db"))
    return lambda out: ["replay", "3", "--out", str(out), "--db", db]


def victim(folder: Path) -> Path:
    path = folder / "victim.txt"
    path.write_text(VICTIM, encoding="utf-8")
    return path


def guessing(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Make every new temporary file's first name the one an attacker guessed (:data:`GUESS`),
    the next a random one; returns the random parts tried, in order."""
    tried: list[str] = []
    real = _common.token_hex

    def token_hex(nbytes: int | None = None) -> str:
        tried.append(GUESS if not tried or tried[-1] != GUESS else real(nbytes))
        return tried[-1]

    # raising=False: before the fix nothing here drew random names, and the test must fail on
    # what the command wrote, not on this.
    monkeypatch.setattr(_common, "token_hex", token_hex, raising=False)
    return tried


def is_page(path: Path) -> bool:
    """A regular file (not a link) holding an HTML page."""
    return (
        path.is_file()
        and not path.is_symlink()
        and "<html" in path.read_text(encoding="utf-8").lower()
    )


# -- report and replay -------------------------------------------------------------------------


def test_a_link_at_the_old_temporary_name_is_left_alone(page: PageCommand, tmp_path: Path) -> None:
    """``ln -s victim.txt .r.html.$$.tmp; exec evoplat report ... --out r.html`` overwrote the
    victim with the page and left ``r.html`` a link to it."""
    target = victim(tmp_path)
    out = tmp_path / "pages" / "r.html"
    out.parent.mkdir()
    planted = out.with_name(f".{out.name}.{os.getpid()}.tmp")  # this process runs the command
    planted.symlink_to(target)

    done = cli(*page(out))
    assert done.code == 0, done.stderr
    assert target.read_text(encoding="utf-8") == VICTIM
    assert is_page(out)
    assert planted.is_symlink() and planted.readlink() == target
    assert sorted(os.listdir(out.parent)) == sorted([out.name, planted.name])  # no temp left


def test_a_link_at_a_guessed_random_name_is_left_alone(
    page: PageCommand, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Temporary files are created exclusively: one whose random name was guessed and planted
    is passed over for another name."""
    target = victim(tmp_path)
    out = tmp_path / "r.html"
    planted = tmp_path / f".{out.name}.{GUESS}.tmp"
    planted.symlink_to(target)
    tried = guessing(monkeypatch)

    done = cli(*page(out))
    assert done.code == 0, done.stderr
    assert tried[:1] == [GUESS] and len(tried) == 2  # the guessed name, then another
    assert target.read_text(encoding="utf-8") == VICTIM
    assert is_page(out)
    assert planted.is_symlink()
    assert sorted(os.listdir(tmp_path)) == sorted([out.name, planted.name, target.name])


def test_a_link_at_out_is_replaced_not_followed(page: PageCommand, tmp_path: Path) -> None:
    target = victim(tmp_path)
    out = tmp_path / "r.html"
    out.symlink_to(target)
    done = cli(*page(out))
    assert done.code == 0, done.stderr
    assert target.read_text(encoding="utf-8") == VICTIM
    assert is_page(out)


@pytest.fixture
def umask(request: pytest.FixtureRequest) -> Iterator[int]:
    mask = int(request.param)
    previous = os.umask(mask)
    try:
        yield mask
    finally:
        os.umask(previous)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002], indirect=True)
def test_a_page_has_the_permissions_the_umask_gives(
    arrowbot_db: str, tmp_path: Path, umask: int
) -> None:
    """A temporary file is made private (``mkstemp``'s 0600) by some schemes: the page is
    not; it has a new file's permissions, as before."""
    out = tmp_path / "r.html"
    done = cli("report", "tiny", "--out", str(out), "--db", arrowbot_db)
    assert done.code == 0, done.stderr
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask


# -- a page that cannot be written -------------------------------------------------------------


def _limited(size: int) -> Callable[[], None]:
    """A ``preexec_fn``: files of this process may not grow beyond ``size`` bytes (writes
    fail with EFBIG instead of the process being killed by SIGXFSZ)."""

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))

    return limit


LIMIT = 1_000_000
"""Bytes a file may have under the limit: a page holds plotly.js (several MB), so it does not
fit; nothing else the command writes (Python's byte code) comes near."""


@pytest.mark.parametrize("earlier", [False, True], ids=["new", "replacing"])
def test_a_page_over_the_file_size_limit_is_one_line(
    page: PageCommand, tmp_path: Path, earlier: bool
) -> None:
    """``unexpected OSError`` before: now where, why, and that nothing was left."""
    folder = tmp_path / "pages"
    folder.mkdir()
    out = folder / "r.html"
    if earlier:
        out.write_text("the earlier page\n", encoding="utf-8")
    before = sorted(os.listdir(folder))
    env = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"}
    done = subprocess.run(
        [evoplat_exe(), *page(out)], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=600, preexec_fn=_limited(LIMIT),
    )  # fmt: skip
    kept = "the file that was there is unchanged" if earlier else "nothing was left there"
    line = assert_one_error_line(
        Outcome(done.returncode, done.stdout, done.stderr),
        1,
        f"--out {out}: cannot write it (File too large); {kept}",
    )
    assert "unexpected" not in line
    assert sorted(os.listdir(folder)) == before  # no temporary file left
    if earlier:
        assert out.read_text(encoding="utf-8") == "the earlier page\n"


FULL_DISK = """
set -eu
mount -t tmpfs -o size=256k tmpfs "$DISK"
set +e
"$@" >"$REPORT/stdout" 2>"$REPORT/stderr"
echo $? >"$REPORT/rc"
ls -A "$DISK" >"$REPORT/left"
"""


def test_a_report_onto_a_full_disk_is_one_line(arrowbot_db: str, tmp_path: Path) -> None:
    """A real full disk: a 256 KB tmpfs mounted in a private mount namespace."""
    disk = tmp_path / "disk"
    disk.mkdir()
    report = tmp_path / "report"
    report.mkdir()
    out = disk / "r.html"
    env = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"}
    env |= {"DISK": str(disk), "REPORT": str(report)}
    command = [evoplat_exe(), "report", "tiny", "--out", str(out), "--db", arrowbot_db]
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", FULL_DISK, "sh", *command], env=env,
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a private mount namespace: {done.stderr.strip()}")
    outcome = Outcome(
        int((report / "rc").read_text()),
        (report / "stdout").read_text(),
        (report / "stderr").read_text(),
    )
    line = assert_one_error_line(
        outcome, 1, f"--out {out}: cannot write it (No space left on device); nothing was left"
    )
    assert "unexpected" not in line
    assert (report / "left").read_text() == ""  # no temporary file on the disk


# -- export ------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_an_export_never_writes_through_links_planted_in_its_folder(
    arrowbot_db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str
) -> None:
    """Links planted in the new folder the moment it is made - at each table's name, its part
    files' old names, and the random names guessed - are never written through: the victim is
    unchanged and the export is the same as one made undisturbed."""
    target = victim(tmp_path)
    args = ["tiny", "--db", arrowbot_db, "--format", fmt, "--quiet"]
    clean = tmp_path / "clean"
    done = cli("export", *args, "--out", str(clean))
    assert done.code == 0, done.stderr

    make_beside = _swap.make_beside
    planted: list[str] = []

    def planting(where: Path) -> Path:
        folder = make_beside(where)
        for table in TABLES:
            for name in (
                f"{table}.{fmt}",
                f"{table}.{fmt}.part0",
                f"{table}.{fmt}.part1",
                f".{table}.{fmt}.part0.{GUESS}.tmp",
                f".{table}.{fmt}.{GUESS}.tmp",
            ):
                (folder / name).symlink_to(target)
                planted.append(name)
        return folder

    monkeypatch.setattr(_swap, "make_beside", planting)
    tried = guessing(monkeypatch)
    out = tmp_path / "results" / "tiny"
    done = cli("export", *args, "--out", str(out))
    assert target.read_bytes() == VICTIM.encode()
    assert done.code == 0, done.stderr
    assert planted and GUESS in tried
    files = sorted(p.name for p in out.iterdir() if not p.is_symlink())
    assert files == sorted(f"{table}.{fmt}" for table in TABLES)
    for name in files:
        assert (out / name).is_file()
        assert (out / name).read_bytes() == (clean / name).read_bytes(), name


def test_the_folder_of_an_export_is_private_while_it_is_written(
    arrowbot_db: str, tmp_path: Path
) -> None:
    """An export into a shared folder (mode 777) was written into a hidden folder of mode 777,
    in which anyone could plant links at the names of the files still to come. It is 700 until
    it is switched into place, with the mode of the folder it replaces."""
    parent = tmp_path / "shared"
    out = parent / "tiny"
    out.mkdir(parents=True)
    for folder in (parent, out):
        folder.chmod(0o777)
    env = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"}
    env["EVOPLAT_CRASH_AT"] = "export-table:1:stop"
    command = [evoplat_exe(), "export", "tiny", "--out", str(out), "--db", arrowbot_db, "-q"]
    proc = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        wait_until(
            lambda: psutil.Process(proc.pid).status() == psutil.STATUS_STOPPED,
            "the export to stop after its first table",
            processes=[proc],
        )
        (beside,) = (p for p in parent.iterdir() if p.name.startswith(_swap.PREFIX))
        assert stat.S_IMODE(beside.stat().st_mode) == 0o700
        assert sorted(os.listdir(beside)) == ["runs.parquet"]
    finally:
        proc.send_signal(signal.SIGCONT)
        _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert stat.S_IMODE(out.stat().st_mode) == 0o777
    assert sorted(os.listdir(out)) == sorted(f"{table}.parquet" for table in TABLES)
    assert sorted(os.listdir(parent)) == ["tiny"]
