"""PyBullet, imported without its ``pybullet build time: ...`` line.

PyBullet's C extension writes that line to standard error when it is imported: noise on every
replay, evaluation and assembly run, in the user's terminal or log. So the import runs with
file descriptor 2 pointed at ``/dev/null`` (only for the import: a PyBullet error later still
reaches the user).
"""

from __future__ import annotations

import ctypes
import os
import sys
from types import ModuleType


def _quiet_import() -> ModuleType:
    loaded: ModuleType | None = sys.modules.get("pybullet")
    if loaded is not None:
        return loaded
    libc = ctypes.CDLL(None)
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet

        libc.fflush(None)  # anything C still buffers goes to /dev/null too
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    module: ModuleType = pybullet
    return module


pb = _quiet_import()

__all__ = ["pb"]
