"""The ``evoplat`` command line (typer)."""

from __future__ import annotations

from evoplat.cli._app import app

__all__ = ["app", "main"]


def main() -> None:
    """Console-script entry point."""
    app()
