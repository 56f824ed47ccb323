"""The report as one self-contained, offline HTML page (plotly.js included once)."""

from __future__ import annotations

import datetime as dt
import hashlib
import html
import json
import math
import re
from collections.abc import Iterable, Sequence
from typing import Any

import pandas as pd

from evoplat.analysis._conditions import (
    ALL_PAIRS_UP_TO,
    comparisons,
    curves,
    final_values,
    grid_summary,
    sweep_values,
)
from evoplat.analysis._figures import as_text, plot_curves, plot_fronts, plot_sweep
from evoplat.analysis._report_data import BestGenome, ReportData

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 0 2rem 4rem; color: #222; max-width: 1400px; }
nav { position: sticky; top: 0; background: #fff; padding: .5rem 0; border-bottom: 1px solid #ddd;
      z-index: 10; }
nav a { margin-right: 1rem; }
h1 { margin-top: 1rem; } h2 { margin-top: 2.5rem; border-bottom: 1px solid #eee; }
table { border-collapse: collapse; margin: .5rem 0 1rem; font-size: .9rem; }
th, td { border: 1px solid #ddd; padding: .2rem .5rem; text-align: right; }
th { background: #f5f5f5; } td.text, th.text { text-align: left; }
pre { background: #f7f7f7; padding: .75rem; overflow-x: auto; font-size: .85rem; }
.note { color: #555; font-size: .9rem; } .figure { margin: 1rem 0; }
details { margin: .5rem 0 1rem; }
"""


def _e(value: object) -> str:
    return html.escape(str(value), quote=True)


def _number(value: object) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return f"{value:.6g}"
    return str(value)


def table(frame: pd.DataFrame, *, text_columns: Sequence[str] = ()) -> str:
    """A DataFrame as an HTML table, numbers to 6 significant digits, every cell escaped."""
    text = set(text_columns)
    head = "".join(f'<th class="{"text" if c in text else ""}">{_e(c)}</th>' for c in frame.columns)
    body = []
    for row in frame.itertuples(index=False):
        cells = "".join(
            f'<td class="{"text" if c in text else ""}">{_e(_number(v))}</td>'
            for c, v in zip(frame.columns, row, strict=True)
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def figure_id(name: str) -> str:
    """The HTML id of the figure called ``name``: ``figure-`` and the name's letters, digits,
    ``_`` and ``-`` (at most 40), then a hash of the whole name, so that two names never share
    an id. Names come from parameter and summary keys, and plotly writes the id into HTML and
    JavaScript unescaped: nothing else of a name may reach it."""
    safe = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:40]
    digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:10]
    return f"figure-{safe}-{digest}" if safe else f"figure-{digest}"


def _figure(fig: Any, name: str) -> str:
    fig.update_layout(height=460, margin={"t": 60, "l": 60, "r": 20, "b": 50})
    div = fig.to_html(
        full_html=False,
        include_plotlyjs=False,
        div_id=figure_id(name),
        config={"responsive": True, "displaylogo": False},
    )
    return f'<div class="figure" data-figure="{_e(name)}">{div}</div>'


def _toml(document: dict[str, Any]) -> str:
    """The stored job as TOML (tables of scalars and lists, as job files are)."""
    lines = []
    for table_name, values in document.items():
        if not isinstance(values, dict):
            continue
        lines.append(f"[{table_name}]")
        for key, value in values.items():
            if value is None:
                continue
            name = key if key.replace("_", "").isalnum() else json.dumps(key)
            lines.append(f"{name} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return json.dumps(value)


def _when(seconds: float | None) -> str:
    if seconds is None or math.isnan(seconds):
        return "-"
    return dt.datetime.fromtimestamp(seconds, dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def _section(anchor: str, title: str, body: Iterable[str]) -> str:
    return f'<section id="{anchor}"><h2>{_e(title)}</h2>{"".join(body)}</section>'


def _experiment_section(data: ReportData) -> str:
    exp, runs = data.experiment, data.runs
    counts = runs["status"].value_counts().sort_index()
    started = runs["started_at"].dropna()
    finished = runs["finished_at"].dropna()
    wall = (
        f"{(finished.max() - started.min()):.0f} s (first start to last finish)"
        if len(started) and len(finished)
        else "-"
    )
    facts = pd.DataFrame(
        [
            ("experiment", exp.name),
            ("family", data.family),
            ("objectives", ", ".join(data.objectives)),
            ("conditions", f"{len(data.groups)} ({', '.join(data.by) or 'nothing swept'})"),
            ("runs", ", ".join(f"{n} {s}" for s, n in counts.items())),
            ("genomes recorded", f"{data.genomes:,}"),
            ("created", _when(exp.created_at)),
            ("wall time", wall),
            ("code version", exp.code_version),
            ("job file", exp.job_file or "-"),
            ("database", data.url or "-"),
        ],
        columns=["", "value"],
    )
    document = exp.spec.get("document", {})
    return _section(
        "experiment",
        f"Experiment {exp.name}",
        [
            table(facts, text_columns=["", "value"]),
            "<details><summary>the job as stored</summary>",
            f"<pre>{_e(_toml(document))}</pre></details>",
        ],
    )


def _summary_section(data: ReportData) -> str:
    columns = [data.objective_column(o) for o in data.objectives]
    columns = [c for c in columns if c in data.generations.columns]
    summary = grid_summary(data.generations, data.runs, metrics=columns, by=data.by)
    return _section(
        "conditions",
        "Conditions: final values",
        [
            '<p class="note">One row per condition (grid point). For each objective, the value '
            "of the best genome at each run's last generation: mean, median and 95% t-interval "
            "over the runs (clipped to the range the metric takes), and the median generation at "
            "which the runs first had their final value.</p>",
            table(summary, text_columns=["group"]),
        ],
    )


def _curves_section(data: ReportData) -> str:
    parts = [
        '<p class="note">Mean over the runs of each condition with its 95% t-interval; '
        f"every {data.every}th generation is drawn (and each run's last).</p>"
        if data.every > 1
        else '<p class="note">Mean over the runs of each condition with its 95% t-interval.</p>'
    ]
    for objective in data.objectives:
        column = data.objective_column(objective)
        if column not in data.generations.columns:
            continue
        c = curves(data.generations, data.runs, metric=column, by=data.by)
        fig = plot_curves(c, title=f"{column} over time", y_label=column, order=data.groups)
        parts.append(_figure(fig, f"curve-{column}"))
    return _section("curves", "Objectives over time", parts)


def _sweep_section(data: ReportData) -> str:
    parts = [
        f'<p class="note">Each objective against each swept parameter at generations '
        f"{', '.join(map(str, data.at))} (mean and 95% interval; the other swept keys held "
        "apart).</p>"
    ]
    for parameter in data.by:
        for objective in data.objectives:
            column = data.objective_column(objective)
            if column not in data.generations.columns:
                continue
            values = sweep_values(
                data.generations, data.runs, metric=column, parameter=parameter, at=data.at
            )
            fig = plot_sweep(values, parameter=parameter, metric=column)
            parts.append(_figure(fig, f"sweep-{parameter}-{column}"))
    return _section("sweeps", "Sweep panels", parts)


def _comparisons_section(data: ReportData) -> str:
    parts = [
        '<p class="note">Pairs of conditions at each generation (every pair with up to '
        f"{ALL_PAIRS_UP_TO} conditions; with more, the pairs that differ in one swept key, "
        "in neighbouring values): two-sided Mann-Whitney U "
        "(scipy), p-values Holm-corrected over the pairs of one generation, and the "
        "Vargha-Delaney A effect size (the probability that a run of the first condition has "
        "the larger value; 0.5: no difference).</p>"
    ]
    for objective in data.objectives:
        column = data.objective_column(objective)
        if column not in data.generations.columns:
            continue
        frame = comparisons(data.generations, data.runs, metric=column, at=data.at, by=data.by)
        parts.append(f"<h3>{_e(column)}</h3>")
        parts.append(table(frame, text_columns=["a", "b"]))
    return _section("comparisons", "Comparisons between conditions", parts)


def _fronts_section(data: ReportData) -> str:
    parts = []
    if len(data.objectives) >= 2 and not data.fronts.empty:
        x, y = data.objectives[0], data.objectives[1]
        if x in data.fronts.columns and y in data.fronts.columns:
            fig = plot_fronts(data.fronts, x=x, y=y, title="final Pareto fronts", order=data.groups)
            parts.append(_figure(fig, "fronts"))
    if "front_size" in data.generations.columns:
        c = curves(data.generations, data.runs, metric="front_size", by=data.by)
        fig = plot_curves(c, title="front size over time", y_label="genomes", order=data.groups)
        parts.append(_figure(fig, "curve-front_size"))
    return _section("fronts", "Pareto fronts", parts)


def _family_section(data: ReportData) -> str:
    parts = [
        f'<p class="note">What the {_e(data.family)} family and the algorithm summarise each '
        "generation (for the best genome, or over the population).</p>"
    ]
    for column in data.other_columns:
        c = curves(data.generations, data.runs, metric=column, by=data.by)
        fig = plot_curves(c, title=f"{column} over time", y_label=column, order=data.groups)
        parts.append(_figure(fig, f"curve-{column}"))
    parts.extend(_convergence_density(data))
    parts.extend(_lineages(data))
    return _section("family", "Family summaries", parts)


def _convergence_density(data: ReportData) -> list[str]:
    """Arrowbot's mu against the time to convergence (fig. 3.6's density), per run."""
    primary = data.objective_column(data.objectives[0])
    if "mu_l1" not in data.generations.columns or primary not in data.generations.columns:
        return []
    import plotly.graph_objects as go

    reached = final_values(data.generations, data.runs, metric=primary, by=data.by)
    mu = final_values(data.generations, data.runs, metric="mu_l1", by=data.by)
    both = reached.merge(mu[["run_id", "value"]], on="run_id", suffixes=("", "_mu"))
    fig = go.Figure(
        go.Histogram2d(
            x=both["reached"],
            y=both["value_mu"],
            colorscale="Blues",
            nbinsx=30,
            nbinsy=20,
            colorbar={"title": "runs"},
        )
    )
    fig.update_layout(
        title=as_text(f"final mu_l1 against the generation {primary} reached its final value"),
        xaxis_title="generation of convergence",
        yaxis_title="mu_l1 (final)",
    )
    return [_figure(fig, "density-mu")]


def _lineages(data: ReportData) -> list[str]:
    """Scaffolding lineages: each lineage's coefficients against the generation it was born."""
    coefficients = [c for c in data.lineages.columns if c.startswith("coefficient_")]
    if data.lineages.empty or not coefficients:
        return []
    import plotly.graph_objects as go

    fig = go.Figure()
    for i, name in enumerate(coefficients):
        fig.add_trace(
            go.Scatter(
                x=data.lineages["born_generation"],
                y=data.lineages[name],
                mode="markers",
                name=f"alpha_{i}",
                marker={"size": 5, "opacity": 0.6},
            )
        )
    fig.update_layout(
        title="scaffolding coefficients of the lineages, by the generation each was born",
        xaxis_title="generation born",
        yaxis_title="alpha",
        yaxis_type="log",
    )
    return [_figure(fig, "lineages")]


def _best_section(data: ReportData) -> str:
    parts = []
    for best in data.best:
        parts.append(_best_genome(best, data))
    if not parts:
        parts.append("<p>No generation recorded yet.</p>")
    return _section("best", "Best genome of each condition", parts)


def _best_genome(best: BestGenome, data: ReportData) -> str:
    metrics = pd.DataFrame([best.metrics])
    steps = pd.DataFrame(
        [
            {
                "genome": s.genome_id,
                "born": s.birth_generation,
                "operator": s.operator,
                **{o: s.metrics.get(o, math.nan) for o in data.objectives},
                **{f"change of {o}": s.change.get(o, math.nan) for o in data.objectives},
            }
            for s in best.ancestry
        ]
    )
    replay = f"<p>Replay it: <code>{_e(best.replay)}</code></p>" if best.replay is not None else ""
    return (
        f"<h3>{_e(best.group)}</h3>"
        f"<p>run {best.run_id}, genome {best.genome_id} (best at generation {best.generation})"
        "</p>"
        + table(metrics)
        + replay
        + "<details><summary>the genome</summary>"
        + f"<pre>{_e(json.dumps(best.genome, indent=1))}</pre></details>"
        + f"<details><summary>its ancestry: {len(best.ancestry)} genomes from the initial "
        "population</summary>" + _steps(steps) + "</details>"
    )


LONG_ANCESTRY = 60
"""A longer ancestry is printed as text columns rather than an HTML table (a fifth of the
bytes: a sweep's 42 best genomes with 600 ancestors each would otherwise weigh 4.6 MB)."""


def _steps(steps: pd.DataFrame) -> str:
    if len(steps) <= LONG_ANCESTRY:
        return table(steps, text_columns=["operator"])
    cells = [[str(c) for c in steps.columns]] + [
        [_number(v) for v in row] for row in steps.itertuples(index=False)
    ]
    widths = [max(len(row[i]) for row in cells) for i in range(len(steps.columns))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True)) for row in cells]
    return f"<pre>{_e(chr(10).join(lines))}</pre>"


def _failures_section(data: ReportData) -> str:
    if data.failures.empty:
        return _section("failures", "Failures", ["<p>No evaluation failed.</p>"])
    shown = data.failures.head(200)
    note = (
        f'<p class="note">{len(data.failures)} failed attempts; the first 200 are shown.</p>'
        if len(data.failures) > 200
        else ""
    )
    return _section(
        "failures",
        "Failures",
        [note, table(shown, text_columns=["worker", "error"])],
    )


SECTIONS = (
    ("experiment", "experiment"),
    ("conditions", "conditions"),
    ("curves", "over time"),
    ("sweeps", "sweeps"),
    ("comparisons", "comparisons"),
    ("fronts", "fronts"),
    ("family", "family"),
    ("best", "best genomes"),
    ("failures", "failures"),
)


def report_sections(data: ReportData) -> list[str]:
    """The report's sections as HTML fragments (the dashboard shows the same)."""
    if data.generations.empty:
        waiting = "<p>No generation recorded yet: the runs are queued or just starting.</p>"
        return [
            _experiment_section(data),
            _section("conditions", "Conditions", [waiting]),
            _failures_section(data),
        ]
    return [
        _experiment_section(data),
        _summary_section(data),
        _curves_section(data),
        _sweep_section(data) if data.by and data.at else "",
        _comparisons_section(data) if len(data.groups) > 1 and data.at else "",
        _fronts_section(data),
        _family_section(data),
        _best_section(data),
        _failures_section(data),
    ]


def report_html(data: ReportData) -> str:
    """The whole page: one ``<script>`` with plotly.js, then the sections."""
    from plotly.offline import get_plotlyjs

    nav = "".join(f'<a href="#{a}">{_e(t)}</a>' for a, t in SECTIONS)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(data.experiment.name)}: evoplat report</title>"
        f"<style>{_STYLE}</style>"
        f'<script type="text/javascript">{get_plotlyjs()}</script>'
        "</head><body>"
        f"<nav>{nav}</nav>"
        f"<h1>{_e(data.experiment.name)}</h1>"
        f'<p class="note">evoplat report, read in {data.seconds:.1f} s. '
        "Every figure's toolbar has a button that downloads it as PNG.</p>"
        + "".join(report_sections(data))
        + "</body></html>\n"
    )
