"""Query run databases: pandas DataFrames of runs, generations, genomes, fronts and ancestry,
the numbers per condition (grid point) behind the report, and plotly figures drawn from them.

Example::

    import evoplat.analysis as ea
    runs = ea.runs_frame("evoplat.db", "quickstart")
    gens = ea.generations_frame("evoplat.db", "quickstart")
    ea.plot_curves(ea.curves(gens, runs, metric="best_error")).show()
    ea.comparisons(gens, runs, metric="best_error", at=[100, 200])

The ``*_table`` functions and :func:`selected_runs` build the same frames from an open
:class:`~evoplat.store.StoreReader` (one snapshot), part by part: ``evoplat export`` and
``evoplat report`` use them.
"""

from __future__ import annotations

from evoplat.analysis._conditions import (
    ALL_PAIRS_UP_TO,
    By,
    comparisons,
    condition_labels,
    curves,
    default_generations,
    final_values,
    grid_summary,
    neighbour_pairs,
    numeric_columns,
    sweep_values,
    swept_keys,
    values_at,
)
from evoplat.analysis._figures import colour, plot_curves, plot_fronts, plot_sweep
from evoplat.analysis._frames import (
    ancestry_frame,
    failures_frame,
    final_fronts_frame,
    final_fronts_table,
    flatten,
    fronts_frame,
    generations_frame,
    generations_table,
    genomes_frame,
    genomes_table,
    lineages_frame,
    lineages_table,
    population_frame,
    runs_frame,
    runs_table,
    selected_runs,
)
from evoplat.analysis._replay import genome_lineage, replay_page, replay_title
from evoplat.analysis._report_data import BestGenome, ReportData, read_report
from evoplat.analysis._report_page import report_html, report_sections
from evoplat.analysis._stats import CONFIDENCE, Comparison, Interval, holm, mean_interval

__all__ = [
    "ALL_PAIRS_UP_TO",
    "CONFIDENCE",
    "BestGenome",
    "By",
    "Comparison",
    "Interval",
    "ReportData",
    "ancestry_frame",
    "colour",
    "comparisons",
    "condition_labels",
    "curves",
    "default_generations",
    "failures_frame",
    "final_fronts_frame",
    "final_fronts_table",
    "final_values",
    "flatten",
    "fronts_frame",
    "generations_frame",
    "generations_table",
    "genome_lineage",
    "genomes_frame",
    "genomes_table",
    "grid_summary",
    "holm",
    "lineages_frame",
    "lineages_table",
    "mean_interval",
    "neighbour_pairs",
    "numeric_columns",
    "plot_curves",
    "plot_fronts",
    "plot_sweep",
    "population_frame",
    "read_report",
    "replay_page",
    "replay_title",
    "report_html",
    "report_sections",
    "runs_frame",
    "runs_table",
    "selected_runs",
    "sweep_values",
    "swept_keys",
    "values_at",
]
