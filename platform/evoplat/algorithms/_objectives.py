"""What the Pareto algorithms share: finding an objective's metric, and rounding a value through
the format selection compares it in (as the original servers did)."""

from __future__ import annotations

from typing import Any

from evoplat.families import Family, MetricSpec


def find_metric(family: Family[Any], name: str) -> MetricSpec | None:
    """The family's metric called ``name`` (``None``: it has none)."""
    return next((m for m in family.metrics if m.name == name), None)


def rounded(value: float, fmt: str | None) -> float:
    """``value`` printed with ``fmt`` and read back (NaN and infinities as they are)."""
    if fmt is None or value != value or value in (float("inf"), float("-inf")):
        return value
    return float(fmt % value)
