"""Crash points, for the crash tests of exact resume (``tests/driver/test_crash_points.py``).

With ``EVOPLAT_CRASH_AT=record:N`` in the environment the process kills itself with SIGKILL
inside its N-th generation write: after the generation's statements, before their commit - the
worst moment for a crash. Without the variable a crash point costs one attribute test.
"""

from __future__ import annotations

import os
import signal

VARIABLE = "EVOPLAT_CRASH_AT"

_where, _, _nth = os.environ.get(VARIABLE, "").partition(":")
_target = int(_nth) if _nth.isdigit() else 0
_seen = {"record": 0}


def crash_point(name: str) -> None:
    """Die here if the environment asks for it (see the module docstring)."""
    if not _target or name != _where:
        return
    _seen[name] += 1
    if _seen[name] == _target:
        os.kill(os.getpid(), signal.SIGKILL)
