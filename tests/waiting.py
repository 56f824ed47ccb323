"""Waiting for a state, never for a moment: the one polling helper the tests share.

A test that needs something to have happened (a row written, a line logged, a process busy)
waits for that state with :func:`wait_until`. The timeout is only a backstop for a hang, so it is
generous; when a process the state depends on exits first, the wait fails at once, with the
last lines of that process's log, instead of sleeping out the timeout.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import psutil

BACKSTOP = 300.0
"""Seconds after which a wait gives up: long enough that a loaded 2-core machine never reaches it
for a state that does come, short enough that a hang costs minutes, not the CI's hour."""


class ProcessGone(AssertionError):
    """A process a wait depended on exited before the state came."""


def log_tail(path: Path | None, lines: int = 30) -> str:
    """The last ``lines`` lines of the log at ``path`` (or a note that there is none)."""
    if path is None:
        return "(no log)"
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        return f"(no log at {path}: {error.strerror})"
    tail = text.splitlines()[-lines:]
    return "\n".join(tail) if tail else f"({path} is empty)"


def _exit_code(process: subprocess.Popen[bytes] | subprocess.Popen[str] | int) -> int | None:
    """The exit code of ``process`` if it has exited (``-1`` for a pid whose code is unknown)."""
    if isinstance(process, int):
        try:
            gone = psutil.Process(process).status() == psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            gone = True
        return -1 if gone else None
    return process.poll()


def wait_until(
    condition: Callable[[], object],
    what: str,
    seconds: float = BACKSTOP,
    *,
    processes: Iterable[subprocess.Popen[bytes] | subprocess.Popen[str] | int] = (),
    log: Path | None = None,
    interval: float = 0.05,
) -> None:
    """Wait until ``condition()`` is true.

    Fails naming ``what`` after ``seconds``, or at once when one of ``processes`` (``Popen``
    objects or pids) has exited before the condition held; either failure shows the last lines
    of ``log``. The condition is checked once more after a process is seen gone, so a state
    reached just before the process exited still counts.
    """
    watched = list(processes)
    deadline = time.monotonic() + seconds
    while True:
        if condition():
            return
        for process in watched:
            code = _exit_code(process)
            if code is not None:
                if condition():
                    return
                pid = process if isinstance(process, int) else process.pid
                raise ProcessGone(
                    f"process {pid} exited (code {code}) before {what}; its log ends:\n"
                    f"{log_tail(log)}"
                )
        if time.monotonic() > deadline:
            raise AssertionError(
                f"timed out after {seconds:.0f} s waiting for {what}; the log ends:\n"
                f"{log_tail(log)}"
                if log is not None
                else f"timed out after {seconds:.0f} s waiting for {what}"
            )
        time.sleep(interval)
