"""Plotly figures from the frames: first gather the numbers (``*_curves``), then draw them."""

from __future__ import annotations

import math

import pandas as pd
import plotly.graph_objects as go


def curves(
    generations: pd.DataFrame,
    runs: pd.DataFrame,
    *,
    metric: str = "best_error",
    by: str | None = None,
) -> pd.DataFrame:
    """Mean and 95% confidence interval of ``metric`` per generation, per value of ``by``.

    Args:
        generations: :func:`generations_frame`.
        runs: :func:`runs_frame` (for the ``by`` column, a dotted parameter name).
        metric: a column of ``generations`` (``best_error``, ``mu_l1``, ``front_size``, ...).
        by: group runs by this parameter (default: the first swept parameter, if any).

    Returns:
        Columns ``group``, ``generation``, ``mean``, ``low``, ``high``, ``runs``.
    """
    if by is None:
        swept = [c for c in runs.columns if runs[c].nunique(dropna=False) > 1 and "." in c]
        by = swept[0] if swept else None
    frame = generations[["run_id", "generation", metric]].copy()
    if by is not None:
        frame = frame.merge(runs[["run_id", by]], on="run_id")
        frame["group"] = by + " = " + frame[by].astype(str)
    else:
        frame["group"] = "all runs"
    stats = (
        frame.groupby(["group", "generation"])[metric].agg(["mean", "std", "count"]).reset_index()
    )
    half = 1.96 * stats["std"].fillna(0.0) / stats["count"].map(lambda n: math.sqrt(max(n, 1)))
    stats["low"] = stats["mean"] - half
    stats["high"] = stats["mean"] + half
    return stats.rename(columns={"count": "runs"})[
        ["group", "generation", "mean", "low", "high", "runs"]
    ]


def plot_curves(data: pd.DataFrame, *, title: str = "", y_label: str = "") -> go.Figure:
    """Lines with 95% bands, one per group, from :func:`curves`."""
    fig = go.Figure()
    for group, part in data.groupby("group", sort=True):
        x = part["generation"].tolist()
        fig.add_trace(
            go.Scatter(
                x=x + x[::-1],
                y=part["high"].tolist() + part["low"].tolist()[::-1],
                fill="toself",
                line={"width": 0},
                opacity=0.2,
                showlegend=False,
                hoverinfo="skip",
                name=str(group),
            )
        )
        fig.add_trace(go.Scatter(x=x, y=part["mean"], mode="lines", name=str(group)))
    fig.update_layout(title=title, xaxis_title="generation", yaxis_title=y_label or "value")
    return fig
