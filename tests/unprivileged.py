"""Running a command as a user that may not write what this one made (tests run as root,
whom file permissions do not stop)."""

from __future__ import annotations

import os
import pwd
import shlex
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest


def other_user() -> tuple[str, ...]:
    """What to put before a command to run it as a user that may not write the copies: the
    user ``nobody`` when running as root (skips if that cannot be done), nothing otherwise."""
    if os.geteuid() != 0:
        return ()
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root, and setpriv (util-linux) is not installed")
    nobody = pwd.getpwnam("nobody")
    prefix = (setpriv, f"--reuid={nobody.pw_uid}", f"--regid={nobody.pw_gid}", "--clear-groups")
    probe = subprocess.run(
        [*prefix, sys.executable, "-c", "import evoplat.cli"], capture_output=True, text=True
    )
    if probe.returncode != 0:
        pytest.skip(f"the user nobody cannot import evoplat from {sys.executable}")
    return prefix


def launcher(path: Path, command: Sequence[str], home: Path) -> Path:
    """Write an executable script at ``path`` that runs ``command`` (another user's, see
    :func:`other_user`) with its arguments, from ``home`` and with ``HOME`` there: for helpers
    that take the program to start, not a command line. ``home`` must be open to that user."""
    path.write_text(
        "#!/bin/sh\n"
        f"cd {shlex.quote(str(home))} || exit 1\n"
        f"export HOME={shlex.quote(str(home))}\n"
        f'exec {shlex.join(command)} "$@"\n'
    )
    path.chmod(0o755)
    return path
