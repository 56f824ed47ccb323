"""click's exceptions, from wherever this typer takes click."""

from __future__ import annotations

try:  # typer >= 0.22 carries its own copy of click
    from typer._click import exceptions as click_exceptions
except ImportError:  # pragma: no cover - older typer uses click itself
    # (the same module under another name: mypy sees two definitions of one name)
    from click import exceptions as click_exceptions  # type: ignore[no-redef]

__all__ = ["click_exceptions"]
