"""The installed ``evoplat`` console script in real subprocesses, what it said, and what a
folder holds before and after."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Outcome:
    code: int
    stdout: str
    stderr: str


def assert_one_error_line(out: Outcome, code: int, *says: str) -> str:
    """The command failed with ``code`` and said so in one line on stderr (``error: ...``,
    holding every one of ``says``), with nothing on stdout and no traceback."""
    context = f"exit {out.code}\nstdout: {out.stdout!r}\nstderr: {out.stderr!r}"
    assert out.code == code, context
    assert "Traceback" not in out.stderr + out.stdout, context
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), context
    assert out.stdout == "", context
    for fragment in says:
        assert fragment in lines[0], f"{fragment!r} not in the error line: {context}"
    return lines[0]


def run_all(
    commands: list[list[str]],
    cwd: Path,
    env: dict[str, str] | None = None,
    prefix: tuple[str, ...] = (),
) -> list[Outcome]:
    """The installed console script in subprocesses, a few side by side, with ``EVOPLAT_DB``
    unset unless ``env`` sets it; ``prefix`` goes before it (e.g. to run as another user)."""
    exe = shutil.which("evoplat", path=str(Path(sys.executable).parent))
    assert exe, "the evoplat console script is not installed in this environment"
    environ = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"} | (env or {})
    outcomes = []
    for start in range(0, len(commands), PARALLEL):
        procs = [
            subprocess.Popen(
                [*prefix, exe, *args],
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
