"""Plotly figures drawn from the numbers of :mod:`._conditions` (gather first, then draw).

Every condition keeps one colour in every figure of a page (its place in the sorted list of
conditions), and its line and band share it and one legend group, so that hiding a condition
in the legend hides its band too.

Plotly renders a subset of HTML in titles, axis titles, legend names, hover labels and
category ticks (``<b>``, ``<a href>``, ...). Every such text here comes from a run database
(parameter and summary keys, condition labels, swept values), so it is escaped with
:func:`as_text`: plotly shows it as typed and renders no markup from it.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import Any

import pandas as pd
import plotly.graph_objects as go
from plotly.colors import qualitative

PALETTE: tuple[str, ...] = tuple(qualitative.Plotly) + tuple(qualitative.D3[1::2])
"""The conditions' colours, in order."""


def as_text(value: object) -> str:
    """``value`` as text plotly shows as typed (``<b>`` stays ``<b>``, never bold)."""
    return html.escape(str(value), quote=False)


def _category(value: Any) -> Any:
    """A value on an axis: numbers as they are, strings (categories) escaped like names."""
    return as_text(value) if isinstance(value, str) else value


def colour(index: int) -> str:
    """The colour of the ``index``-th condition (cycling after :data:`PALETTE`)."""
    return PALETTE[index % len(PALETTE)]


def _translucent(hex_colour: str, alpha: float = 0.2) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def _colours(groups: Sequence[str], order: Sequence[str] | None) -> dict[str, str]:
    ordered = list(order) if order is not None else sorted(set(groups))
    return {g: colour(i) for i, g in enumerate(ordered)}


def plot_curves(
    data: pd.DataFrame,
    *,
    title: str = "",
    y_label: str = "",
    order: Sequence[str] | None = None,
) -> go.Figure:
    """A line (the mean) and its 95% band per condition, from :func:`curves`.

    ``order`` fixes the conditions' colours (default: sorted), so that several figures of
    one page agree. Titles and names are text, shown as typed (see :func:`as_text`).
    """
    fig = go.Figure()
    colours = _colours(data["group"].astype(str).tolist(), order)
    for group, part in data.groupby("group", sort=True):
        name, c = as_text(group), colours.get(str(group), colour(len(colours)))
        x = part["generation"].tolist()
        fig.add_trace(
            go.Scatter(
                x=x + x[::-1],
                y=part["high"].tolist() + part["low"].tolist()[::-1],
                fill="toself",
                fillcolor=_translucent(c),
                line={"width": 0, "color": c},
                showlegend=False,
                hoverinfo="skip",
                legendgroup=name,
                name=name,
            )
        )
        fig.add_trace(
            go.Scatter(
                x=x,
                y=part["mean"],
                mode="lines",
                name=name,
                legendgroup=name,
                line={"color": c},
                customdata=part[["low", "high", "runs"]].to_numpy(),
                hovertemplate="generation %{x}<br>mean %{y:.6g}<br>95% interval "
                "%{customdata[0]:.6g} to %{customdata[1]:.6g}<br>%{customdata[2]} runs"
                "<extra>%{fullData.name}</extra>",
            )
        )
    fig.update_layout(
        title=as_text(title),
        xaxis_title="generation",
        yaxis_title=as_text(y_label or "value"),
        legend={"title": {"text": "condition"}},
    )
    return fig


def plot_sweep(data: pd.DataFrame, *, parameter: str, metric: str, title: str = "") -> go.Figure:
    """``metric`` against ``parameter`` at a few generations, from :func:`sweep_values`: one
    line with 95% error bars per generation (and per value of the other swept keys). Titles,
    names and string values are text, shown as typed (see :func:`as_text`)."""
    fig = go.Figure()
    keys = list(data.groupby(["generation", "others"], sort=True).groups)
    for i, (generation, others) in enumerate(keys):
        part = data[(data["generation"] == generation) & (data["others"] == others)]
        name = as_text(f"generation {generation}" + (f", {others}" if others else ""))
        fig.add_trace(
            go.Scatter(
                x=[_category(v) for v in part["value"].tolist()],
                y=part["mean"],
                mode="lines+markers",
                name=name,
                line={"color": colour(i)},
                error_y={
                    "type": "data",
                    "symmetric": False,
                    "array": (part["high"] - part["mean"]).tolist(),
                    "arrayminus": (part["mean"] - part["low"]).tolist(),
                },
            )
        )
    fig.update_layout(
        title=as_text(title or f"{metric} against {parameter}"),
        xaxis_title=as_text(parameter),
        yaxis_title=as_text(metric),
    )
    return fig


def plot_fronts(
    data: pd.DataFrame,
    *,
    x: str,
    y: str,
    title: str = "",
    order: Sequence[str] | None = None,
) -> go.Figure:
    """The genomes of final Pareto fronts, ``x`` against ``y``, one colour per condition (from
    :func:`final_fronts_frame` with a ``group`` column): each run's front is a step line
    through its members, the runs of a condition one trace (broken between runs), so that a
    sweep of thousands of runs stays a few dozen traces. Titles and names are text, shown as
    typed (see :func:`as_text`)."""
    fig = go.Figure()
    colours = _colours(data["group"].astype(str).tolist(), order)
    for group, part in data.groupby("group", sort=True):
        name, c = as_text(group), colours.get(str(group), colour(len(colours)))
        xs: list[float | None] = []
        ys: list[float | None] = []
        hover: list[str] = []
        for run_id, front in part.groupby("run_id", sort=True):
            front = front.sort_values([x, y])
            xs += [*front[x].astype(float).tolist(), None]
            ys += [*front[y].astype(float).tolist(), None]
            hover += [*(f"run {run_id}, genome {g}" for g in front["genome_id"]), ""]
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                mode="lines+markers",
                line={"shape": "hv", "color": c, "width": 1},
                marker={"size": 6, "color": c},
                name=name,
                legendgroup=name,
                text=hover,
                hovertemplate="%{text}<br>"
                + as_text(x)
                + " %{x:.6g}<br>"
                + as_text(y)
                + " %{y:.6g}"
                "<extra>%{fullData.name}</extra>",
            )
        )
    fig.update_layout(title=as_text(title), xaxis_title=as_text(x), yaxis_title=as_text(y))
    return fig
