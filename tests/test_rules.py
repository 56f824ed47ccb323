"""The written rules, run by `make test` as tests: mypy strict over the platform and the
workers, ruff's checks and its formatting over the whole repository. (The import rules are in
test_layout.py: import-linter's contracts.)"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

BIN = Path(sys.executable).parent


def run(*command: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True)


@pytest.mark.slow
def test_mypy_strict() -> None:
    """pyproject.toml's [tool.mypy]: strict, every package, unchecked imports only for the
    untyped third-party packages it names.

    Incremental, with the cache that `make lint` shares (.mypy_cache, which mypy keeps out of
    git): a module is checked again when it or a module it depends on changed, so a fresh
    clone checks everything once and a later run only what changed.
    """
    proc = run(str(BIN / "mypy"))
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_check() -> None:
    proc = run(str(BIN / "ruff"), "check", "--no-cache", ".")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_format() -> None:
    proc = run(str(BIN / "ruff"), "format", "--check", "--no-cache", ".")
    assert proc.returncode == 0, proc.stdout + proc.stderr
