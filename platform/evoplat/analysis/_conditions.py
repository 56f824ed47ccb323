"""Numbers per condition (grid point): curves, final values, summaries and comparisons.

A condition is one combination of swept values; by default every swept key takes part, so
that no two grid points are pooled into one curve. Each function takes the frames of
:mod:`._frames` (``runs_frame``, ``generations_frame``) and returns a DataFrame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise

import numpy as np
import pandas as pd

from evoplat.analysis._stats import compare_conditions, mean_interval, t_half_widths
from evoplat.errors import InputError

By = str | Sequence[str] | None
"""How runs are grouped: ``None`` (every swept key), one dotted key, or several."""


def swept_keys(runs: pd.DataFrame) -> list[str]:
    """The dotted parameter columns whose value differs between runs (the sweep's keys)."""
    return [
        c
        for c in runs.columns
        if "." in c and c != "experiment.seed" and runs[c].nunique(dropna=False) > 1
    ]


def group_keys(runs: pd.DataFrame, by: By) -> list[str]:
    """The keys ``by`` names, checked against the runs' columns."""
    keys = swept_keys(runs) if by is None else [by] if isinstance(by, str) else list(by)
    for key in keys:
        if key not in runs.columns:
            known = ", ".join(c for c in runs.columns if "." in c)
            raise InputError(f"unknown parameter {key!r} to group by (the runs have: {known})")
    return keys


def condition_labels(runs: pd.DataFrame, by: By = None) -> pd.Series:
    """Each run's condition as a label, ``"family.p_morphology = 0.2, algorithm.p_cc = 1.0"``
    (``"all runs"`` when nothing is swept), indexed by run id."""
    keys = group_keys(runs, by)
    if not keys:
        return pd.Series("all runs", index=runs["run_id"].to_numpy(), dtype=object)
    parts = [key + " = " + runs[key].astype(str) for key in keys]
    label = parts[0]
    for part in parts[1:]:
        label = label + ", " + part
    return pd.Series(label.to_numpy(), index=runs["run_id"].to_numpy(), dtype=object)


def check_metric(generations: pd.DataFrame, metric: str) -> None:
    """A one-line error naming the metrics there are, if ``metric`` is not one of them."""
    known_columns = numeric_columns(generations)
    if metric not in known_columns:
        known = ", ".join(known_columns)
        raise InputError(f"unknown metric {metric!r} (the generations have: {known})")


def numeric_columns(generations: pd.DataFrame) -> list[str]:
    """The columns of a generations frame that can be plotted (not ids or positions)."""
    skip = {"run_id", "generation", "best_genome_id"}
    return [
        c
        for c in generations.columns
        if c not in skip and pd.api.types.is_numeric_dtype(generations[c])
    ]


def metric_bounds(generations: pd.DataFrame, metric: str) -> tuple[float, float]:
    """The range ``metric`` takes in these runs: intervals are clipped to it."""
    values = generations[metric].astype(float)
    if values.notna().any():
        return float(values.min()), float(values.max())
    return (-math.inf, math.inf)


def _labelled(generations: pd.DataFrame, runs: pd.DataFrame, metric: str, by: By) -> pd.DataFrame:
    check_metric(generations, metric)
    labels = condition_labels(runs, by)
    frame = generations[["run_id", "generation", metric]].copy()
    frame["group"] = frame["run_id"].map(labels)
    return frame[frame["group"].notna()]


def curves(
    generations: pd.DataFrame,
    runs: pd.DataFrame,
    *,
    metric: str = "best_error",
    by: By = None,
) -> pd.DataFrame:
    """Mean, median and 95% t-interval of ``metric`` per generation and condition.

    Args:
        generations: :func:`generations_frame`.
        runs: :func:`runs_frame` (for the swept parameters).
        metric: a numeric column of ``generations`` (``best_error``, ``mu_l1``, ``front_size``...).
        by: group runs by these dotted parameters (default: every swept one, so each grid
            point is one curve).

    Returns:
        Columns ``group``, ``generation``, ``mean``, ``median``, ``low``, ``high``, ``runs``;
        the interval is clipped to the range the metric takes in these runs.

    Raises:
        InputError: an unknown metric or parameter.
    """
    frame = _labelled(generations, runs, metric, by)
    stats = (
        frame.groupby(["group", "generation"])[metric]
        .agg(["mean", "median", "std", "count"])
        .reset_index()
    )
    half = t_half_widths(stats["std"].to_numpy(), stats["count"].to_numpy())
    low, high = metric_bounds(generations, metric)
    stats["low"] = np.maximum(stats["mean"] - half, low)
    stats["high"] = np.minimum(stats["mean"] + half, high)
    return stats.rename(columns={"count": "runs"})[
        ["group", "generation", "mean", "median", "low", "high", "runs"]
    ]


def final_values(
    generations: pd.DataFrame, runs: pd.DataFrame, *, metric: str, by: By = None
) -> pd.DataFrame:
    """Each run's value of ``metric`` at its last recorded generation, and the first
    generation at which the run had that value (when it was reached).

    Columns: ``run_id``, ``group``, ``generation``, ``value``, ``reached``.
    """
    frame = _labelled(generations, runs, metric, by).sort_values(["run_id", "generation"])
    last = frame.groupby("run_id").tail(1).set_index("run_id")
    final = frame["run_id"].map(last[metric])
    hit = frame[frame[metric] == final]
    reached = hit.groupby("run_id")["generation"].min()
    out = last.rename(columns={metric: "value"})[["group", "generation", "value"]].copy()
    out["reached"] = reached.reindex(out.index)
    return out.reset_index()


def values_at(
    generations: pd.DataFrame,
    runs: pd.DataFrame,
    *,
    metric: str,
    generation: int,
    by: By = None,
) -> dict[str, list[float]]:
    """The runs' values of ``metric`` at ``generation``, per condition (runs that have not
    reached it yet are left out)."""
    frame = _labelled(generations, runs, metric, by)
    at = frame[frame["generation"] == generation]
    return {str(g): part[metric].astype(float).tolist() for g, part in at.groupby("group")}


def grid_summary(
    generations: pd.DataFrame,
    runs: pd.DataFrame,
    *,
    metrics: Sequence[str],
    by: By = None,
) -> pd.DataFrame:
    """One row per condition: runs finished and in all, and for each metric its final value
    over the runs (mean, median, 95% interval) and the median generation it was reached at.

    Columns: ``group``, ``finished``, ``runs``, then per metric ``<m> mean``, ``<m> median``,
    ``<m> low``, ``<m> high``, ``<m> reached``.
    """
    labels = condition_labels(runs, by)
    status = runs.set_index("run_id")["status"]
    rows: dict[str, dict[str, object]] = {}
    for group in sorted(set(labels.tolist())):
        members = labels.index[labels == group]
        rows[group] = {
            "group": group,
            "finished": int((status.reindex(members) == "finished").sum()),
            "runs": len(members),
        }
    for metric in metrics:
        final = final_values(generations, runs, metric=metric, by=by)
        bounds = metric_bounds(generations, metric)
        for group, part in final.groupby("group"):
            iv = mean_interval(part["value"].to_numpy(), bounds)
            row = rows[str(group)]
            row[f"{metric} mean"] = iv.mean
            row[f"{metric} median"] = iv.median
            row[f"{metric} low"] = iv.low
            row[f"{metric} high"] = iv.high
            row[f"{metric} reached"] = float(part["reached"].median())
    return pd.DataFrame(list(rows.values()))


def default_generations(generations: pd.DataFrame, count: int = 3) -> list[int]:
    """Generations to compare at when none are given: ``count`` of them evenly spaced up to
    the last one every run has reached (e.g. 150, 300, 600 of 600... as 200, 400, 600)."""
    if generations.empty:
        return []
    common = int(generations.groupby("run_id")["generation"].max().min())
    present = sorted(int(g) for g in set(generations["generation"]) if g <= common)
    # The nearest generation the frame holds (a frame read every n-th generation lacks some).
    picks = {
        min(present, key=lambda g: (abs(g - round(common * (i + 1) / count)), g))
        for i in range(count)
    }
    return sorted(picks)


ALL_PAIRS_UP_TO = 8
"""With at most this many conditions every pair is compared; with more, neighbours only."""


def neighbour_pairs(runs: pd.DataFrame, by: By = None) -> list[tuple[str, str]]:
    """Pairs of conditions that differ in one key only, and there in neighbouring values
    (0.1 against 0.15, not against 0.9): a sweep of 42 grid points gives 61 such pairs
    instead of 861."""
    keys = group_keys(runs, by)
    labels = condition_labels(runs, keys)
    table = runs.set_index("run_id")[keys].assign(label=labels).drop_duplicates("label")
    pairs: list[tuple[str, str]] = []
    for key in keys:
        others = [k for k in keys if k != key]
        groups = table.groupby(others, sort=True, dropna=False) if others else [((), table)]
        for _, group in groups:
            ordered = group.sort_values(key)["label"].tolist()
            pairs.extend(pairwise(ordered))
    return pairs


def comparisons(
    generations: pd.DataFrame,
    runs: pd.DataFrame,
    *,
    metric: str,
    at: Sequence[int] | None = None,
    by: By = None,
    pairs: str = "auto",
) -> pd.DataFrame:
    """Pairs of conditions compared at each generation of ``at`` (default:
    :func:`default_generations`): two-sided Mann-Whitney U, Holm-corrected over the pairs of
    one generation, and the Vargha-Delaney A effect size.

    ``pairs``: ``"all"``, ``"neighbours"`` (:func:`neighbour_pairs`), or ``"auto"`` (all of
    them up to :data:`ALL_PAIRS_UP_TO` conditions, else neighbours).

    Columns: ``generation``, ``a``, ``b``, ``n_a``, ``n_b``, ``u``, ``p``, ``p_holm``, ``a12``,
    ``mean_a``, ``mean_b``.
    """
    if pairs not in ("auto", "all", "neighbours"):
        raise InputError(f"pairs {pairs!r}: expected 'auto', 'all' or 'neighbours'")
    at = list(default_generations(generations) if at is None else at)
    many = condition_labels(runs, by).nunique() > ALL_PAIRS_UP_TO
    chosen = (
        neighbour_pairs(runs, by) if pairs == "neighbours" or (pairs == "auto" and many) else None
    )
    rows = []
    for generation in at:
        samples = values_at(generations, runs, metric=metric, generation=generation, by=by)
        for c in compare_conditions(samples, chosen):
            rows.append(
                {
                    "generation": generation,
                    "a": c.a,
                    "b": c.b,
                    "n_a": c.n_a,
                    "n_b": c.n_b,
                    "u": c.u,
                    "p": c.p,
                    "p_holm": c.p_holm,
                    "a12": c.a12,
                    "mean_a": float(np.mean(samples[c.a])),
                    "mean_b": float(np.mean(samples[c.b])),
                }
            )
    columns = ["generation", "a", "b", "n_a", "n_b", "u", "p", "p_holm", "a12"]
    return pd.DataFrame(rows, columns=[*columns, "mean_a", "mean_b"])


def sweep_values(
    generations: pd.DataFrame,
    runs: pd.DataFrame,
    *,
    metric: str,
    parameter: str,
    at: Sequence[int] | None = None,
) -> pd.DataFrame:
    """``metric`` against one swept ``parameter`` at some generations, the other swept keys
    held apart: one row per (generation, other keys, parameter value).

    Columns: ``generation``, ``others`` (the other keys' label, ``""`` if none), ``value``
    (the parameter's), ``mean``, ``low``, ``high``, ``runs``.
    """
    group_keys(runs, [parameter])
    check_metric(generations, metric)
    at = list(default_generations(generations) if at is None else at)
    others = [k for k in swept_keys(runs) if k != parameter]
    other_label = condition_labels(runs, others) if others else None
    bounds = metric_bounds(generations, metric)
    value_of = runs.set_index("run_id")[parameter]
    rows = []
    for generation in at:
        part = generations.loc[generations["generation"] == generation, ["run_id", metric]]
        part = part.assign(
            value=part["run_id"].map(value_of),
            others="" if other_label is None else part["run_id"].map(other_label),
        )
        for (others_label, value), cell in part.groupby(["others", "value"], sort=True):
            iv = mean_interval(cell[metric].to_numpy(), bounds)
            rows.append(
                {
                    "generation": generation,
                    "others": others_label,
                    "value": value,
                    "mean": iv.mean,
                    "low": iv.low,
                    "high": iv.high,
                    "runs": iv.n,
                }
            )
    columns = ["generation", "others", "value", "mean", "low", "high", "runs"]
    return pd.DataFrame(rows, columns=columns)
