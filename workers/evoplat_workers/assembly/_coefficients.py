"""The scaffolding coefficients alpha of a lineage, as pure functions (spec: assembly.md
"Meta-evolution of scaffolding").

The meta-evolution algorithm owns alpha (one vector per lineage) and calls these with its own
random stream; the family's genome is the controller only, and its evaluation returns the
fitness components, never F_S.

* :func:`random_coefficients`: five values 2**k, k uniform in -4..4.
* :func:`mutate_coefficients`: one uniformly chosen coefficient multiplied or divided by 2
  (1/2 each); unbounded [code], or redrawn (index and direction) while the result is outside
  [2**-4, 2**4] [text].
* :func:`scaffolded_fitness`: F_S = F_P' + a0 F_L + a1 F_X + a2 F_A + a3 F_F + a4 F_C, with
  F_P' the position fitness before the collision gate (``f_p_ungated``) [code].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from evoplat.families import GenomeFormatError, RandomStream

__all__ = [
    "COEFFICIENTS",
    "COMPONENTS",
    "MAX_EXPONENT",
    "coefficients_from_json",
    "mutate_coefficients",
    "random_coefficients",
    "scaffolded_fitness",
]

COEFFICIENTS = 5
"""The length of alpha."""

COMPONENTS = ("f_l", "f_x", "f_a", "f_f", "f_c")
"""The fitness components alpha weighs, in coefficient order (a0 weighs f_l, ...)."""

MAX_EXPONENT = 4
"""Initial coefficients are 2**k for k in -MAX_EXPONENT..MAX_EXPONENT; [text] bounds."""

_LOW = 2.0**-MAX_EXPONENT
_HIGH = 2.0**MAX_EXPONENT


def random_coefficients(rng: RandomStream) -> tuple[float, ...]:
    """Five coefficients 2**k, each k uniform in -4..4 (one ``rng.below(9)`` each, in order)."""
    span = 2 * MAX_EXPONENT + 1
    return tuple(2.0 ** (rng.below(span) - MAX_EXPONENT) for _ in range(COEFFICIENTS))


def mutate_coefficients(
    alpha: Sequence[float], rng: RandomStream, bounded: bool = False
) -> tuple[float, ...]:
    """Multiply or divide one uniformly chosen coefficient by 2.

    Draws: ``rng.below(5)`` for the coefficient, then ``rng.below(2)`` (0 halves, 1 doubles).
    With ``bounded`` [text], both are drawn again while the new value would leave
    [2**-4, 2**4]; unbounded is the original code's behaviour.

    Raises:
        ValueError: ``alpha`` does not have five finite positive values, or (bounded) one of
            them is already outside the bounds, where no move would be accepted for sure.
    """
    values = _checked(alpha)
    if bounded and any(not _LOW <= a <= _HIGH for a in values):
        raise ValueError(f"coefficients {values} are outside [2**-4, 2**4]; cannot bound them")
    while True:
        index = rng.below(COEFFICIENTS)
        changed = values[index] * 2.0 if rng.below(2) else values[index] / 2.0
        if not bounded or _LOW <= changed <= _HIGH:
            break
    return (*values[:index], changed, *values[index + 1 :])


def scaffolded_fitness(components: Mapping[str, float], alpha: Sequence[float]) -> float:
    """F_S = f_p_ungated + a0 f_l + a1 f_x + a2 f_a + a3 f_f + a4 f_c (alpha: five finite
    numbers >= 0; ``components`` holds at least those metrics)."""
    values = _checked(alpha, zero=True)
    total = float(components["f_p_ungated"])
    for a, name in zip(values, COMPONENTS, strict=True):
        total += a * float(components[name])
    return total


def coefficients_from_json(obj: Any) -> tuple[float, ...] | None:
    """The coefficients of the spec's JSON form ``{"coefficients": [a0..a4], "controller":
    {...}}``, or ``None`` if it has none (e.g. a bare controller).

    Raises:
        GenomeFormatError: the coefficients are not five finite numbers >= 0 (0 switches a
            component off).
    """
    if not isinstance(obj, dict) or "coefficients" not in obj:
        return None
    raw = obj["coefficients"]
    if not isinstance(raw, list) or len(raw) != COEFFICIENTS:
        raise GenomeFormatError(
            f"assembly genome: coefficients must be a list of {COEFFICIENTS} numbers, got "
            f"{raw!r:.60}"
        )
    out = []
    for i, v in enumerate(raw):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise GenomeFormatError(
                f"assembly genome: coefficients[{i}] must be a number, got {v!r:.40}"
            )
        try:
            number = float(v)
        except OverflowError:
            number = math.inf
        if not (math.isfinite(number) and number >= 0):
            raise GenomeFormatError(
                f"assembly genome: coefficients[{i}] must be finite and >= 0, got {v!r:.40}"
            )
        out.append(number)
    return tuple(out)


def _checked(alpha: Sequence[float], *, zero: bool = False) -> tuple[float, ...]:
    values = tuple(float(a) for a in alpha)
    if len(values) != COEFFICIENTS or not all(
        math.isfinite(a) and (a > 0 or (zero and a == 0)) for a in values
    ):
        kind = "non-negative" if zero else "positive"
        raise ValueError(f"alpha must be {COEFFICIENTS} finite {kind} numbers, got {values}")
    return values
