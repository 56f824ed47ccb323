"""evoplat: a distributed job-queue platform for evolutionary-robotics experiments."""

from __future__ import annotations

from evoplat._version import code_version, package_version

__all__ = ["__version__", "code_version", "package_version"]


def __getattr__(name: str) -> str:
    """``evoplat.__version__``, read from the package metadata on first use."""
    if name == "__version__":
        return package_version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
