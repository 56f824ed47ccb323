"""Crash points, for the crash tests of exact resume (``tests/driver/test_crash_points.py``).

With ``EVOPLAT_CRASH_AT=record:N`` in the environment the process kills itself with SIGKILL
inside its N-th generation write: after the generation's statements, before their commit - the
worst moment for a crash. ``record:N:stop`` stops it with SIGSTOP instead (a hung driver): on
Postgres with the generation's statements sent in the pipeline (its run's row locked), before
its COMMIT. ``record:N:disconnect`` (Postgres) ends the process's database session just after
the N-th generation's COMMIT landed, before the driver has read that it did (a connection that
dies at the worst moment for the driver). Without the variable a crash point costs one
attribute test.

``evoplat export`` has two (``tests/cli/test_export.py``): ``export-table:N`` once the N-th of
its six files is complete in the new export's folder, and ``export-switched:1`` just after that
folder was renamed into place, before the earlier export is removed.
"""

from __future__ import annotations

import os
import signal

VARIABLE = "EVOPLAT_CRASH_AT"

_where, _, _rest = os.environ.get(VARIABLE, "").partition(":")
_nth, _, _how = _rest.partition(":")
_target = int(_nth) if _nth.isdigit() else 0
_signal = {"stop": signal.SIGSTOP, "disconnect": None}.get(_how, signal.SIGKILL)
_seen: dict[str, int] = {}


def crash_point(name: str) -> None:
    """Die here if the environment asks for it (see the module docstring)."""
    if not _target or name != _where:
        return
    _seen[name] = _seen.get(name, 0) + 1
    if _seen[name] == _target and _signal is not None:
        os.kill(os.getpid(), _signal)


def crash_pending(name: str, *, kill: bool = False) -> bool:
    """Whether the next :func:`crash_point` called ``name`` will stop the process (or, with
    ``kill``, kill it)."""
    if not _target or name != _where or _seen.get(name, 0) + 1 != _target or _signal is None:
        return False
    return not kill or _signal == signal.SIGKILL


def disconnect_due(name: str) -> bool:
    """Whether the :func:`crash_point` called ``name`` just passed asks for the session to be
    ended (``:disconnect``; see the module docstring)."""
    return bool(_target) and name == _where and _signal is None and _seen.get(name, 0) == _target
