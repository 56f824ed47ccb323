"""The likely name for a mistyped one ("did you mean p_morphology?")."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def close_match(word: str, known: Iterable[str]) -> str | None:
    """The known name ``word`` most likely misspells, or ``None`` if none is close."""
    matches = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return matches[0] if matches else None


def unknown_name(word: str, known: Iterable[str], noun: str = "key") -> str:
    """``unknown key (did you mean p_morphology?)`` when one known name is close, else
    ``unknown key (known keys: a, b, c)``."""
    names = sorted(known)
    likely = close_match(word, names)
    if likely is not None:
        return f"unknown {noun} (did you mean {likely}?)"
    return f"unknown {noun} (known {noun}s: {', '.join(names) or 'none'})"
