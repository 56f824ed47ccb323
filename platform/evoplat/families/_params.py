"""Declared parameters: what a family or an algorithm accepts in its job-file table."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from evoplat._suggest import unknown_name
from evoplat.errors import ParamError

ParamKind = Literal["int", "float", "str", "bool", "int_list", "float_list", "str_list"]

_KIND_WORDS: dict[str, str] = {
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "bool": "true or false",
    "int_list": "a list of integers",
    "float_list": "a list of numbers",
    "str_list": "a list of strings",
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a family or algorithm.

    Attributes:
        name: the key in the job file's table.
        kind: the value's type.
        default: the value when the key is absent (``None`` with ``nullable`` means "not set").
        help: one line for the job file reference.
        choices: the allowed values of a ``str`` parameter.
        minimum: the smallest allowed value (numbers, and every element of a list).
        maximum: the largest allowed value.
        nullable: whether the parameter may be left unset.
        words: strings accepted besides values of ``kind`` (e.g. ``"identity"`` for a list).
    """

    name: str
    kind: ParamKind
    default: Any
    help: str
    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None
    nullable: bool = False
    words: tuple[str, ...] = ()

    def expected(self) -> str:
        """What this parameter accepts, in words (used in error messages)."""
        if self.words:
            listed = " or ".join(f'"{w}"' for w in self.words)
            return f"{self._expected()} or {listed}"
        return self._expected()

    def _expected(self) -> str:
        if self.choices is not None:
            listed = ", ".join(f'"{c}"' for c in self.choices)
            return (
                f"a list of strings from {listed}"
                if self.kind == "str_list"
                else f"one of {listed}"
            )
        words = _KIND_WORDS[self.kind]
        bounds = []
        if self.minimum is not None:
            bounds.append(f">= {_fmt(self.minimum)}")
        if self.maximum is not None:
            bounds.append(f"<= {_fmt(self.maximum)}")
        if bounds:
            words += (" with elements " if self.kind.endswith("_list") else " ") + " and ".join(
                bounds
            )
        return words

    def validate(self, value: Any) -> Any:
        """Return ``value`` in canonical form, or raise :class:`ParamError`."""
        if value is None:
            if self.nullable:
                return None
            raise ParamError(self.name, self.expected(), value)
        if self.words and isinstance(value, str):
            if value in self.words:
                return value
            raise ParamError(self.name, self.expected(), value)
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(self.name, self.expected(), value)
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParamError(self.name, self.expected(), value)
            if self.choices is not None and value not in self.choices:
                raise ParamError(self.name, self.expected(), value)
            return value
        if self.kind in ("int", "float"):
            return self._number(value)
        if not isinstance(value, Sequence) or isinstance(value, str | bytes):
            raise ParamError(self.name, self.expected(), value)
        if self.kind == "str_list":
            if not all(isinstance(v, str) for v in value):
                raise ParamError(self.name, self.expected(), value)
            if self.choices is not None and any(v not in self.choices for v in value):
                raise ParamError(self.name, self.expected(), value)
            return list(value)
        return [self._number(v) for v in value]

    def _number(self, value: Any) -> int | float:
        integral = self.kind.startswith("int")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(self.name, self.expected(), value)
        if integral and not isinstance(value, int):
            raise ParamError(self.name, self.expected(), value)
        try:
            number: int | float = value if integral else float(value)
        except OverflowError:  # an integer too large for a float (400 digits)
            raise ParamError(self.name, self.expected(), value) from None
        if isinstance(number, float) and not math.isfinite(number):
            raise ParamError(self.name, self.expected(), value)
        if self.minimum is not None and number < self.minimum:
            raise ParamError(self.name, self.expected(), value)
        if self.maximum is not None and number > self.maximum:
            raise ParamError(self.name, self.expected(), value)
        return number


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


def resolve_params(specs: Sequence[ParamSpec], raw: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``raw`` against ``specs`` and fill in defaults.

    Raises:
        ParamError: for an unknown key or a bad value (the key is the parameter's name).
    """
    by_name = {s.name: s for s in specs}
    for key in raw:
        if key not in by_name:
            known = ", ".join(sorted(by_name)) or "none"
            raise ParamError(
                key, f"one of: {known}", has_got=False, detail=unknown_name(key, by_name)
            )
    return {s.name: s.validate(raw[s.name]) if s.name in raw else s.default for s in specs}
