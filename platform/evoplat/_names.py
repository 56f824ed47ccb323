"""Experiment names: what one may hold, checked alike wherever a name is given (a job file's
``experiment.name``, ``--name``, ``evoplat rename``), and how text from a database is shown.

A name may hold any printable character, ``[`` and ``]`` included: it is printed as text,
never as markup. Refused are control characters (which a terminal obeys: ``ESC`` starts an
escape sequence), line and paragraph separators (a name is one line), lone surrogates (not
text) and the bidirectional-text controls, which make a terminal or a page show characters in
another order than they are stored (``U+202E`` shows ``abc`` as ``cba``): a name shown is the
name stored.
"""

from __future__ import annotations

import unicodedata

MAX_NAME_LENGTH = 200
"""Characters of an experiment's name."""

BIDI_CONTROLS = frozenset(
    "\u061c"  # ARABIC LETTER MARK
    "\u200e\u200f"  # LEFT-TO-RIGHT MARK, RIGHT-TO-LEFT MARK
    "\u202a\u202b\u202c\u202d\u202e"  # embeddings, pop, overrides
    "\u2066\u2067\u2068\u2069"  # isolates, pop
)
"""Characters that reorder the text around them when it is shown."""

_UNSAFE_CATEGORIES = frozenset({"Cc", "Cs", "Zl", "Zp"})
"""Control characters (C0, DEL, C1), surrogates, line and paragraph separators."""


def is_unsafe(char: str) -> bool:
    """Whether ``char`` is one that a name must not hold (see the module docstring)."""
    return char in BIDI_CONTROLS or unicodedata.category(char) in _UNSAFE_CATEGORIES


def _code(char: str) -> str:
    """``U+202E`` (and the character's Unicode name where it has one)."""
    name = unicodedata.name(char, "")
    return f"U+{ord(char):04X}" + (f" ({name})" if name else "")


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name an experiment, in words; ``None`` if it can."""
    if not name.strip() or len(name) > MAX_NAME_LENGTH:
        return f"expected a non-empty name of at most {MAX_NAME_LENGTH} printable characters"
    unsafe = next((char for char in name if is_unsafe(char)), None)
    if unsafe is not None:
        kind = (
            "a bidirectional-text control, which shows text in another order than it is stored"
            if unsafe in BIDI_CONTROLS
            else "a control character"
        )
        return (
            f"expected a non-empty name of at most {MAX_NAME_LENGTH} printable characters: "
            f"{_code(unsafe)} at position {name.index(unsafe) + 1} is {kind}"
        )
    if name.isascii() and name.isdigit():
        return "a name must not be all digits (digits mean an id)"
    return None


def visible(text: str) -> str:
    """``text`` with every character that a name must not hold written as its escape
    (``\\x1b``, ``\\u202e``), so that printing it moves no cursor, starts no new line and
    reorders nothing; other text is unchanged. For text from a database, which may predate
    the rules or come from elsewhere (a parameter's value, an error)."""
    if not any(is_unsafe(char) for char in text):
        return text
    return "".join(repr(char)[1:-1] if is_unsafe(char) else char for char in text)
