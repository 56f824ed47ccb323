"""``replay GENOME_ID``: simulate a recorded genome again and write it as one HTML page."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from evoplat.analysis import genome_lineage, replay_page
from evoplat.cli._common import (
    DbOption,
    check_out_file,
    cli_errors,
    fail,
    open_db,
    out,
    write_atomically,
)
from evoplat.jobs import ResolvedRun


@cli_errors
def replay(
    genome_id: Annotated[
        int,
        typer.Argument(
            help="The genome's id in its run (see: evoplat show RUN_ID, or an export).", min=0
        ),
    ],
    out_path: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="The HTML file to write (default: replay-run<RUN>-genome<GENOME>.html here). "
            "Its directory must exist; an existing file is replaced.",
            show_default=False,
        ),
    ] = None,
    run_id: Annotated[
        int | None,
        typer.Option(
            "--run",
            help="The run the genome belongs to; needed when the database holds more than one.",
            show_default=False,
        ),
    ] = None,
    db: DbOption = None,
) -> None:
    """Simulate a recorded genome again and write one self-contained HTML page (it opens
    offline): the recorded metrics beside the replayed ones, the lineage's scaffolding
    coefficients, the controller, an animation of the simulation and its fitness over time.

    Only families with a replay have one (today: assembly).
    """
    if out_path is not None:
        check_out_file(out_path, "replay.html")
    store = open_db(db, read_only=True)
    try:
        with store.snapshot() as reader:
            if run_id is None:
                runs = reader.runs()
                if not runs:
                    raise fail(f"no runs in {store.url} (start one with: evoplat run JOB.toml)")
                if len(runs) > 1:
                    raise fail(
                        f"{store.url} holds {len(runs)} runs and genome ids are per run: give "
                        "--run RUN_ID (see: evoplat status)"
                    )
                run = runs[0]
            else:
                run = reader.run(run_id)
            record = reader.genomes(run.id, [genome_id])[0]
            lineage = genome_lineage(reader, run.id, record.lineage_id)
    finally:
        store.close()
    family = ResolvedRun.of(run).family
    if not family.replayable:
        raise fail(f"family {family.name} has no replay (run {run.id}); only assembly has one")
    path = out_path or Path(f"replay-run{run.id}-genome{record.genome_id}.html")
    check_out_file(path, "replay.html")
    page = replay_page(run, record, lineage, store.url)
    if page is None:
        raise fail(f"family {family.name} has no replay (run {run.id}); only assembly has one")
    write_atomically(path, page)
    recorded = ", ".join(f"{k}={v:.10g}" for k, v in record.metrics.items())
    out.print(
        f"wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB): run {run.id}, genome "
        f"{record.genome_id}; recorded {recorded}",
        markup=False,
    )
