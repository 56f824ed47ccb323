"""evoplat: a distributed job-queue platform for evolutionary-robotics experiments."""

from __future__ import annotations

from evoplat._version import __version__, code_version

__all__ = ["__version__", "code_version"]
