"""Quoting what evoplat prints for a user to paste into a shell."""

from __future__ import annotations

import shlex


def shell_quote(text: str, *, always: bool = False) -> str:
    """``text`` as one POSIX shell word: ``shlex.quote`` (left bare when it holds only safe
    characters), or always in single quotes with ``always`` (how database URLs are shown).
    Whatever ``text`` holds (``$(...)``, quotes, spaces), pasting the word runs nothing."""
    quoted = shlex.quote(text)
    if always and not quoted.startswith("'"):
        return f"'{text}'"
    return quoted
