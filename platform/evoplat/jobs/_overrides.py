"""``--set KEY=VALUE`` overrides of a job document.

KEY is a dotted path (``family.segments``, ``experiment.replicates``, ``sweep.family.p_cc``);
VALUE is a TOML value (``5``, ``0.2``, ``true``, ``[1, 2]``, ``"move"``), or a bare word taken as
a string (``family.morphology_mutation=jump``). Setting a key that the sweep varies removes it
from the sweep: the override wins.
"""

from __future__ import annotations

import copy
import json
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

from evoplat._suggest import close_match
from evoplat.errors import InputError, JobFileError
from evoplat.jobs._nesting import TOO_DEEP, too_deep

_TABLES = ("experiment", "family", "algorithm", "sweep", "execution")


def _likely_table(table: str) -> str:
    likely = close_match(table, _TABLES)
    return f" (did you mean {likely}.?)" if likely else ""


def parse_value(text: str) -> Any:
    """A TOML value, or the text itself when it is not one.

    Raises:
        InputError: a value of arrays or inline tables nested too deeply.
    """
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except ValueError:  # not TOML (TOMLDecodeError), or an integer of over 4300 digits
        return text
    except RecursionError:  # tomllib recurses once per level of arrays and inline tables
        raise InputError(TOO_DEEP) from None
    if too_deep(value):
        raise InputError(TOO_DEEP)
    return value


def apply_overrides(
    document: Mapping[str, Any], overrides: Sequence[str], source: str
) -> dict[str, Any]:
    """A copy of ``document`` with every override applied (and the sweep table flattened)."""
    doc = copy.deepcopy(dict(document))
    if isinstance(doc.get("sweep"), dict):
        doc["sweep"] = dict(_flat(doc["sweep"]))
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        where = f"{source} (--set {_shown(item)})"
        if not sep or not key:
            raise JobFileError(where, "expected KEY=VALUE, e.g. family.segments=5")
        table, _, rest = key.partition(".")
        if table not in _TABLES or not rest:
            raise JobFileError(
                where,
                "the key must start with a table: "
                + ", ".join(t + "." for t in _TABLES)
                + _likely_table(table),
                key=key,
            )
        try:
            value = parse_value(raw.strip())
        except InputError as exc:
            raise JobFileError(where, str(exc), key=key) from None
        target = doc.setdefault(table, {})
        if not isinstance(target, dict):
            raise JobFileError(source, f"must be a table ([{table}])", key=table)
        target[rest] = value
        if table != "sweep":
            sweep = doc.get("sweep")
            if isinstance(sweep, dict):
                sweep.pop(key, None)
    return doc


_SHOWN_LENGTH = 100
"""Characters of an override quoted in a message (a 5,000-deep array is 10,000)."""


def _shown(text: str) -> str:
    """``text`` as typed, or quoted with escapes if it holds a newline or another control
    character (an error message is one line); cut short if it is long."""
    if len(text) > _SHOWN_LENGTH:
        text = text[: _SHOWN_LENGTH - 3] + "..."
    return text if text.isprintable() else json.dumps(text, ensure_ascii=False)


def _flat(table: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    items: list[tuple[str, Any]] = []
    for key, value in table.items():
        if isinstance(value, dict):
            items.extend(_flat(value, f"{prefix}{key}."))
        else:
            items.append((f"{prefix}{key}", value))
    return items
