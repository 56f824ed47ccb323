"""How deeply arrays and tables may be nested in a job file, a ``--set`` value or a genome's
JSON form.

Parsers and everything after them (copying, validating, flattening a sweep) recurse once per
level, and Python stops at about a thousand: a 5,000-deep array would end in a
``RecursionError`` instead of a message. No job or genome needs more than a few levels, so
input nested more than :data:`MAX_NESTING` deep is refused first, measured without recursion.
"""

from __future__ import annotations

from typing import Any

MAX_NESTING = 64
"""Levels of arrays and tables inside each other (a top-level table is one)."""

TOO_DEEP = (
    f"arrays or tables nested more than {MAX_NESTING} levels deep (no job or genome needs "
    "that many)"
)
"""What is said of input nested deeper than :data:`MAX_NESTING`."""


def too_deep(value: Any, limit: int = MAX_NESTING) -> bool:
    """Whether ``value`` holds lists or dicts nested more than ``limit`` levels deep (a list
    or dict is one level, its elements' lists and dicts the next)."""
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children: Any = item.values()
        elif isinstance(item, list | tuple):
            children = item
        else:
            continue
        if depth + 1 > limit:
            return True
        stack.extend((child, depth + 1) for child in children)
    return False
