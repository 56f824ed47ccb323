"""Names are text, never markup: an experiment's name may hold any printable character, ``[``
and ``]`` included, and every table, bar and line prints it as it is (rich would read
``bad[/]`` as a closing tag and stop ``status`` and the drivers' progress bars with a
``MarkupError``, and draw ``[link=...]`` as a disguised terminal hyperlink). Control characters
and bidirectional-text controls are refused alike in a job file's ``experiment.name``, in
``--name`` and in ``rename``: one line, exit status 2, nothing written.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import pty
import re
import select
import sqlite3
import struct
import subprocess
import termios
import time
from contextlib import closing
from pathlib import Path

import pytest

from conftest import write_job
from console_script import assert_one_error_line, cli, evoplat_exe, run_all, tree
from sample_jobs import TINY_JOB

BRACKETS = "bad[/]"
"""rich's closing tag with nothing to close: a ``MarkupError`` wherever it is markup."""
LINK = "[link=https://evil.example/]q[/link]"
"""A terminal hyperlink to another site, shown as ``q``, wherever it is markup."""
HYPERLINK = "\x1b]8;"
"""How a terminal hyperlink (OSC 8) starts."""

REFUSED = {
    "right-to-left override": "tiny\u202egpj.exe",
    "escape": "tiny\x1b[2J",
    "isolate": "a\u2066b",
    "C1 control": "a\x9bb",
    "line separator": "a\u2028b",
}
"""Names that are refused everywhere, by what they hold."""

INLINE = {"submit": [], "run": ["--inline", "-q"]}
"""What each command that takes a job is given besides it (run: no Ray, no bars)."""


def squeezed(text: str) -> str:
    """``text`` without white space and colours: a table wraps a long title at its width, and
    on a terminal each line of it is styled apart."""
    return "".join(re.sub(r"\x1b\[[0-9;]*m", "", text).split())


def submit(db: str, tmp_path: Path, name: str) -> None:
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    out = cli("submit", str(job), "--db", db, "--name", name)
    assert out.code == 0, out.stderr


def test_status_prints_names_with_brackets_as_they_are(db_url: str, tmp_path: Path) -> None:
    for name in (BRACKETS, LINK):
        submit(db_url, tmp_path, name)
    wide = {"COLUMNS": "200"}
    terminal = {**wide, "TTY_COMPATIBLE": "1", "TERM": "xterm-256color"}
    outcomes = run_all(
        [["status", "--db", db_url], ["status", "--db", db_url, "--runs"]], tmp_path, env=wide
    )
    outcomes += run_all([["status", "--db", db_url]], tmp_path, env=terminal)
    for outcome in outcomes:
        assert outcome.code == 0, outcome.stderr
        assert outcome.stderr == ""
        text = squeezed(outcome.stdout)
        assert f"{BRACKETS}(experiment1)" in text, outcome.stdout
        assert f"{LINK}(experiment2)" in text, outcome.stdout
        assert HYPERLINK not in outcome.stdout
    # --json said the names as they are all along.
    out = cli("status", "--db", db_url, "--json")
    assert out.code == 0, out.stderr
    assert {r["experiment"] for r in json.loads(out.stdout)} == {BRACKETS, LINK}


def test_a_run_on_a_terminal_draws_such_names_as_text(tmp_path: Path) -> None:
    db = str(tmp_path / "bars.db")
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    for name in (BRACKETS, LINK):
        out = cli(
            "run", str(job), "--db", db, "--inline", "--name", name, env={"TTY_COMPATIBLE": "1"}
        )
        assert out.code == 0, out.stderr
        assert "\x1b[?25l" in out.stderr, out.stderr  # the bars hid the cursor: a terminal
        assert HYPERLINK not in out.stderr
        assert name[-7:] in out.stderr, out.stderr  # "bad[/]", "[/link]": the bar, as text
    assert statuses(db) == {(BRACKETS, "finished"), (LINK, "finished")}


def test_a_real_run_on_a_pty_finishes(tmp_path: Path) -> None:
    """The console script with its stderr on a pseudo-terminal, as a user at a terminal runs
    it: its progress bar carries the name."""
    db = str(tmp_path / "pty.db")
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 200, 0, 0))
    gone = ("EVOPLAT_DB", "TTY_COMPATIBLE", "FORCE_COLOR", "NO_COLOR")
    env = {k: v for k, v in os.environ.items() if k not in gone}
    env |= {"TERM": "xterm-256color", "COLUMNS": "200"}
    with (tmp_path / "stdout.txt").open("w") as stdout:
        proc = subprocess.Popen(
            [evoplat_exe(), "run", str(job), "--db", db, "--inline", "--name", BRACKETS],
            cwd=tmp_path,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=slave,
        )
    os.close(slave)
    seen = bytearray()
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            if not select.select([master], [], [], 1.0)[0]:
                continue
            try:
                chunk = os.read(master, 65536)
            except OSError as exc:  # EIO: every end of the terminal's other side is closed
                if exc.errno != errno.EIO:
                    raise
                break
            if not chunk:
                break
            seen += chunk
        code = proc.wait(timeout=60)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = seen.decode("utf-8", "replace")
    assert code == 0, text + (tmp_path / "stdout.txt").read_text()
    assert "━" in text, text  # a bar was drawn (it is a terminal)
    assert f"{BRACKETS}: " in text, text
    assert statuses(db) == {(BRACKETS, "finished")}


def statuses(db: str) -> set[tuple[str, str]]:
    with closing(sqlite3.connect(db)) as conn:
        rows = conn.execute(
            "SELECT e.name, r.status FROM runs r JOIN experiments e ON e.id = r.experiment_id"
        ).fetchall()
    return {(str(name), str(status)) for name, status in rows}


# -- refused names: one line, exit status 2, nothing written -----------------------------------


@pytest.mark.parametrize("name", list(REFUSED.values()), ids=list(REFUSED))
def test_a_job_files_name_is_refused(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    quoted = json.dumps(name)  # JSON's escapes are TOML's
    job = write_job(tmp_path, TINY_JOB.replace('"tiny"', quoted), "job.toml")
    before = tree(tmp_path)
    for command in ("submit", "run"):
        line = assert_one_error_line(
            cli(command, str(job), "--db", str(tmp_path / "x.db"), *INLINE[command]),
            2,
            "experiment.name",
            "printable",
        )
        assert name not in line and not any(ch in line for ch in "\x1b\u202e\u2066\x9b\u2028")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("name", list(REFUSED.values()), ids=list(REFUSED))
def test_a_name_option_is_refused(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    job = write_job(tmp_path, TINY_JOB, "job.toml")
    before = tree(tmp_path)
    for command in ("submit", "run"):
        line = assert_one_error_line(
            cli(
                command, str(job), "--db", str(tmp_path / "x.db"), *INLINE[command], "--name", name
            ),
            2,
            "experiment.name",
            "printable",
        )
        assert not any(ch in line for ch in "\x1b\u202e\u2066\x9b\u2028")
    assert tree(tmp_path) == before


def test_rename_refuses_such_names(db_url: str, tmp_path: Path) -> None:
    submit(db_url, tmp_path, "plain")
    for name in REFUSED.values():
        line = assert_one_error_line(cli("rename", "plain", name, "--db", db_url), 2, "printable")
        assert not any(ch in line for ch in "\x1b\u202e\u2066\x9b\u2028")
    out = cli("status", "--db", db_url, "--json")
    assert {r["experiment"] for r in json.loads(out.stdout)} == {"plain"}
    # What may be printed is accepted here as in a job file.
    out = cli("rename", "plain", LINK, "--db", db_url)
    assert out.code == 0, out.stderr
    assert f'to "{LINK}"' in out.stdout
