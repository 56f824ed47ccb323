"""The statistics behind the figures: intervals of a mean, and tests between conditions.

Intervals are Student t-intervals of the mean (with n runs, n - 1 degrees of freedom), clipped
to the range the metric can take (``bounds``): with two runs a t-interval is wide, and a band
that leaves the metric's range (a non-negative metric's band down to -7) says nothing true.
Comparisons are two-sided Mann-Whitney U tests (``scipy.stats.mannwhitneyu``, as the
dissertation's appendix reports them), Holm-corrected over the pairs compared at one generation,
with the Vargha-Delaney A effect size: the probability that a run of the first condition has the
larger value (ties count half).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

CONFIDENCE = 0.95
"""The confidence of every interval the analysis draws or tabulates."""


@dataclass(frozen=True)
class Interval:
    """The mean of n values with its t-interval, and their median."""

    mean: float
    median: float
    low: float
    high: float
    n: int


def mean_interval(
    values: Sequence[float] | np.ndarray,
    bounds: tuple[float, float] = (-math.inf, math.inf),
    confidence: float = CONFIDENCE,
) -> Interval:
    """The mean of ``values`` (NaNs left out) and its t-interval clipped to ``bounds``.

    One value gives an interval of zero width (nothing is known of the spread); none gives NaN.
    """
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, math.nan, 0)
    mean, median = float(x.mean()), float(np.median(x))
    if n == 1:
        return Interval(mean, median, mean, mean, 1)
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    low, high = bounds
    return Interval(mean, median, max(mean - half, low), min(mean + half, high), n)


def t_half_widths(std: np.ndarray, n: np.ndarray, confidence: float = CONFIDENCE) -> np.ndarray:
    """Half-widths of t-intervals for many groups at once (0 where n < 2)."""
    from scipy import stats

    n = np.asarray(n, dtype=np.float64)
    safe = np.maximum(n, 2.0)
    q = stats.t.ppf(0.5 + confidence / 2, safe - 1)
    half = q * np.nan_to_num(np.asarray(std, dtype=np.float64)) / np.sqrt(safe)
    result: np.ndarray = np.where(n >= 2, half, 0.0)
    return result


@dataclass(frozen=True)
class Comparison:
    """One pair of conditions compared at one generation."""

    a: str
    b: str
    n_a: int
    n_b: int
    u: float
    p: float
    p_holm: float
    a12: float
    """Vargha-Delaney A: P(a run of ``a`` has the larger value), ties counted half."""


def compare_conditions(
    samples: Mapping[str, Sequence[float]], pairs: Sequence[tuple[str, str]] | None = None
) -> list[Comparison]:
    """Pairs of conditions compared (two-sided Mann-Whitney U), with p Holm-corrected over
    the pairs compared; ``pairs`` (default: every pair) in the order to report them.

    Conditions with no values are left out; a pair whose values are all equal has p = 1.
    """
    from scipy import stats

    clean = {
        k: np.asarray(v, dtype=np.float64)[~np.isnan(np.asarray(v, dtype=np.float64))]
        for k, v in samples.items()
    }
    clean = {k: v for k, v in clean.items() if v.size}
    raw: list[tuple[str, str, int, int, float, float, float]] = []
    wanted = combinations(clean, 2) if pairs is None else pairs
    for a, b in wanted:
        if a not in clean or b not in clean:
            continue
        x, y = clean[a], clean[b]
        if np.all(np.concatenate([x, y]) == x[0]):
            u, p = x.size * y.size / 2.0, 1.0
        else:
            result = stats.mannwhitneyu(x, y, alternative="two-sided")
            u, p = float(result.statistic), float(result.pvalue)
        raw.append((a, b, int(x.size), int(y.size), u, p, u / (x.size * y.size)))
    adjusted = holm([r[5] for r in raw])
    return [
        Comparison(a, b, na, nb, u, p, p_holm, a12)
        for (a, b, na, nb, u, p, a12), p_holm in zip(raw, adjusted, strict=True)
    ]


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the order given (monotone, at most 1)."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted
