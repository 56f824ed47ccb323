"""Query run databases: pandas DataFrames of runs, generations, genomes, fronts and ancestry,
and plotly figures drawn from them.

Example::

    import evoplat.analysis as ea
    runs = ea.runs_frame("evoplat.db", "quickstart")
    gens = ea.generations_frame("evoplat.db", "quickstart")
    ea.plot_curves(ea.curves(gens, runs, metric="best_error")).show()

The ``*_table`` functions and :func:`selected_runs` build the same frames from an open
:class:`~evoplat.store.StoreReader` (one snapshot), part by part: ``evoplat export`` uses them.
"""

from __future__ import annotations

from evoplat.analysis._figures import curves, plot_curves
from evoplat.analysis._frames import (
    ancestry_frame,
    failures_frame,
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

__all__ = [
    "ancestry_frame",
    "curves",
    "failures_frame",
    "flatten",
    "fronts_frame",
    "generations_frame",
    "generations_table",
    "genomes_frame",
    "genomes_table",
    "lineages_frame",
    "lineages_table",
    "plot_curves",
    "population_frame",
    "runs_frame",
    "runs_table",
    "selected_runs",
]
