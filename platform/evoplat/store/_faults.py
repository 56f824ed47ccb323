"""Crash points, for the crash tests of exact resume (``tests/driver/test_crash_points.py``).

With ``EVOPLAT_CRASH_AT=record:N`` in the environment the process kills itself with SIGKILL
inside its N-th generation write: after the generation's statements, before their commit - the
worst moment for a crash. ``record:N:stop`` stops it with SIGSTOP instead (a hung driver): on
Postgres with the generation's statements sent in the pipeline (its run's row locked), before
its COMMIT. Without the variable a crash point costs one attribute test.
"""

from __future__ import annotations

import os
import signal

VARIABLE = "EVOPLAT_CRASH_AT"

_where, _, _rest = os.environ.get(VARIABLE, "").partition(":")
_nth, _, _how = _rest.partition(":")
_target = int(_nth) if _nth.isdigit() else 0
_signal = signal.SIGSTOP if _how == "stop" else signal.SIGKILL
_seen = {"record": 0}


def crash_point(name: str) -> None:
    """Die here if the environment asks for it (see the module docstring)."""
    if not _target or name != _where:
        return
    _seen[name] += 1
    if _seen[name] == _target:
        os.kill(os.getpid(), _signal)


def crash_pending(name: str, *, kill: bool = False) -> bool:
    """Whether the next :func:`crash_point` called ``name`` will stop the process (or, with
    ``kill``, kill it)."""
    if not _target or name != _where or _seen[name] + 1 != _target:
        return False
    return not kill or _signal == signal.SIGKILL
