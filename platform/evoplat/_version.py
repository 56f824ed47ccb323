"""The package version and the code version recorded with every experiment."""

from __future__ import annotations

import functools
from pathlib import Path


@functools.cache
def package_version() -> str:
    """The installed package's version (``0+unknown`` in a source tree never installed).

    Read on first use: importlib.metadata takes a tenth of a second to import, which
    ``evoplat --help`` need not pay."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("evoplat")
    except PackageNotFoundError:
        return "0+unknown"


def __getattr__(name: str) -> str:
    if name == "__version__":
        return package_version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@functools.cache
def code_version() -> str:
    """``<version>`` plus the git commit (and ``-dirty``) when running from a checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return package_version()
    if not commit:
        return package_version()
    return f"{package_version()}+g{commit}{'-dirty' if dirty else ''}"
