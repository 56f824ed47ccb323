"""``report EXPERIMENT --out report.html``: one self-contained page of an experiment's results."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from evoplat.cli._common import (
    DbOption,
    check_out_file,
    cli_errors,
    fail,
    open_db,
    out,
    write_atomically,
)


def _generations(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        picks = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise fail(
            f"--at {text!r}: expected generations separated by commas, e.g. 100,300,600"
        ) from None
    if not picks or any(g < 0 for g in picks):
        raise fail(f"--at {text!r}: expected generations (0 or more) separated by commas")
    return sorted(set(picks))


@cli_errors
def report(
    experiment: Annotated[str, typer.Argument(metavar="EXPERIMENT", help="Its name or id.")],
    out_path: Annotated[
        Path | None,
        typer.Option(
            "--out",
            metavar="FILE",
            help="The HTML file to write (default: report-<EXPERIMENT>.html here); an existing "
            "file is replaced whole.",
            show_default=False,
        ),
    ] = None,
    db: DbOption = None,
    by: Annotated[
        list[str] | None,
        typer.Option(
            "--by",
            metavar="KEY",
            help="Group runs by this dotted parameter (repeat for several; default: every "
            "swept key, one condition per grid point).",
            show_default=False,
        ),
    ] = None,
    at: Annotated[
        str | None,
        typer.Option(
            "--at",
            metavar="G,G,...",
            help="Generations of the sweep panels and comparisons (default: three, evenly "
            "spaced up to the last generation every run reached).",
            show_default=False,
        ),
    ] = None,
    every: Annotated[
        int | None,
        typer.Option(
            "--every",
            metavar="N",
            min=1,
            help="Draw every N-th generation (default: about 300 per run).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Write one offline HTML page of an experiment: its runs, the final values of each
    condition with intervals, time series, sweep panels, tests between conditions, Pareto
    fronts, family summaries, the best genomes with their ancestry, and failures.

    The database is only read (a snapshot), so a report can be made while drivers write.

    Examples:

      evoplat report quickstart --out report.html

      evoplat report fig3_5 --at 100,300,600 --db results.db
    """
    generations = _generations(at)
    path = out_path or Path(default_report_name(experiment))
    check_out_file(path, "report.html")
    from evoplat.analysis import read_report, report_html

    store = open_db(db, initialize=False, read_only=True)
    try:
        data = read_report(store, experiment, by=by, at=generations, every=every, url=store.url)
    finally:
        store.close()
    page = report_html(data)
    write_atomically(path, page)
    out.print(
        f"wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB): experiment "
        f"{data.experiment.name}, {len(data.runs)} runs in {len(data.groups)} conditions",
        markup=False,
    )


def default_report_name(experiment: str) -> str:
    """``report-<EXPERIMENT>.html``, the name made safe for a file name."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in experiment)
    return f"report-{safe or 'experiment'}.html"
