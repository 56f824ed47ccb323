"""The ``evoplat`` command line as the tests run it - in this process through typer's runner
(:func:`cli`) or as the installed console script in real subprocesses (:func:`run_all`) - what
it said (:class:`Outcome`), whether that was one error line, and what a folder holds before and
after."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from typer.testing import CliRunner

from evoplat.cli import app


class Outcome(NamedTuple):
    """What one command said; unpacks as ``code, stdout, stderr``."""

    code: int
    stdout: str
    stderr: str


_runner = CliRunner()


def cli(*args: str, input: str | None = None, env: dict[str, str | None] | None = None) -> Outcome:
    """``evoplat ARGS`` in this process, through typer's runner: ``input`` is its stdin, and
    each variable of ``env`` is set for the call (unset where its value is None).

    An exception other than ``SystemExit`` is not caught: it fails the test with its traceback,
    as it would have escaped to the user from the console script.
    """
    result = _runner.invoke(app, list(args), input=input, env=env, catch_exceptions=False)
    return Outcome(result.exit_code, result.stdout, result.stderr)


def assert_one_error_line(out: Outcome, code: int | None, *says: str) -> str:
    """The command failed with ``code`` (any non-zero if None) and said so in one line on stderr
    (``error: ...``, holding every one of ``says``), with nothing on stdout and no traceback;
    the line is returned."""
    context = f"exit {out.code}\nstdout: {out.stdout!r}\nstderr: {out.stderr!r}"
    assert out.code != 0, context
    if code is not None:
        assert out.code == code, context
    assert "Traceback" not in out.stderr + out.stdout, context
    lines = out.stderr.splitlines()
    assert len(lines) == 1, context
    line = lines[0]
    assert line.startswith("error: ") and len(line) > len("error: ") + 10, context
    assert out.stdout == "", context
    for fragment in says:
        assert fragment in line, f"{fragment!r} not in the error line: {context}"
    return line


def evoplat_exe() -> str:
    """The path of the ``evoplat`` console script installed beside this Python."""
    exe = shutil.which("evoplat", path=str(Path(sys.executable).parent))
    assert exe, "the evoplat console script is not installed in this environment"
    return exe


def evoplat_command(prefix: Sequence[str] = ()) -> list[str]:
    """The installed console script as a command line, after ``prefix``.

    Run as another user (a ``prefix``, see unprivileged.other_user), the script is handed to
    this Python, which its first lines allow: the launcher line pip writes for a checkout path
    with a space is a shell ``exec`` of the interpreter, and the shell may be refused a Python
    that lives under root's home (a pyenv's), while this Python itself is what other_user()
    checked that user can run.
    """
    exe = evoplat_exe()
    return [*prefix, sys.executable, exe] if prefix else [exe]


def run_all(
    commands: list[list[str]],
    cwd: Path,
    env: dict[str, str] | None = None,
    prefix: tuple[str, ...] = (),
) -> list[Outcome]:
    """The installed console script in subprocesses, a few side by side, with ``EVOPLAT_DB``
    unset unless ``env`` sets it; ``prefix`` goes before it (e.g. to run as another user)."""
    command = evoplat_command(prefix)
    environ = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"} | (env or {})
    outcomes = []
    for start in range(0, len(commands), PARALLEL):
        procs = [
            subprocess.Popen(
                [*command, *args],
                cwd=cwd,
                env=environ,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for args in commands[start : start + PARALLEL]
        ]
        for proc in procs:
            stdout, stderr = proc.communicate(timeout=600)
            outcomes.append(Outcome(proc.returncode, stdout, stderr))
    return outcomes


PARALLEL = 3
"""Processes at once: each spends a second or two importing evoplat, on two shared cores."""


def everything(directory: Path) -> list[str]:
    """Every file and folder under ``directory``, SQLite's ``-wal`` and ``-shm`` included."""
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*"))


def tree(directory: Path) -> list[str]:
    """The files and folders under ``directory`` but SQLite's ``-wal``, ``-shm`` and
    ``-journal`` files, which come and go with open connections."""
    return sorted(
        str(p.relative_to(directory))
        for p in directory.rglob("*")
        if not p.name.endswith(("-wal", "-shm", "-journal"))
    )


HEAVY = ("pandas", "pyarrow", "scipy", "plotly", "ray", "alembic", "starlette", "uvicorn")
"""Libraries that a light command (``--help``, ``status``) must not import: each costs start-up."""


def modules_after(args: list[str], cwd: Path) -> set[str]:
    """The top-level modules a real ``evoplat ARGS`` process has imported when it exits."""
    code = (
        "import atexit, json, sys\n"
        "atexit.register(lambda: print(json.dumps(sorted({m.split('.')[0] for m in "
        "sys.modules})), file=sys.stderr))\n"
        f"sys.argv = ['evoplat', *{args!r}]\n"
        "from evoplat.cli import main\n"
        "main()\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stderr.strip().splitlines()[-1]))
