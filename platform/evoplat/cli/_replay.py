"""``replay GENOME_ID`` or ``replay --best``: simulate a recorded genome again and write it
as one HTML page."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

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
from evoplat.cli._status import best_genome_id, best_run, objective

if TYPE_CHECKING:
    from evoplat.records import RunRecord
    from evoplat.store import StoreReader

# The analysis (pandas, the family's simulator) is imported when a page is made, so that
# `evoplat replay --help` and its input errors come at once.


@cli_errors
def replay(
    genome_id: Annotated[
        int | None,
        typer.Argument(
            help="The genome's id in its run (see: evoplat show RUN_ID, or an export); "
            "or give --best instead.",
            min=0,
            show_default=False,
        ),
    ] = None,
    best: Annotated[
        bool,
        typer.Option(
            "--best",
            help="Replay the best genome instead (of the first objective, in the last recorded "
            "generation, as evoplat show names it): of --run, else of the best run of "
            "--experiment (or of the database's only experiment).",
        ),
    ] = False,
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
            help="The run the genome belongs to; needed when the database (or --experiment) "
            "holds more than one.",
            show_default=False,
        ),
    ] = None,
    experiment: Annotated[
        str | None,
        typer.Option(
            "--experiment",
            help="Only runs of this experiment (name or id); with --best, needed when the "
            "database holds more than one.",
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
    if best and genome_id is not None:
        raise fail(
            f"give a GENOME_ID or --best, not both (--best finds the genome itself; "
            f"drop {genome_id} or --best)"
        )
    if not best and genome_id is None:
        raise fail(
            "give the GENOME_ID to replay, or --best for the best genome "
            "(see: evoplat replay --help)"
        )
    if out_path is not None:
        check_out_file(out_path, "replay.html")
    from evoplat.analysis import genome_lineage, replay_page
    from evoplat.jobs import ResolvedRun

    store = open_db(db, read_only=True)
    try:
        with store.snapshot() as reader:
            run = _the_run(reader, store.url, run_id, experiment, best=best)
            if genome_id is None:
                genome_id = best_genome_id(reader, run)
                assert genome_id is not None  # _the_run gave a run with a generation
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
    which = ""
    if best:
        of = f"run {run.id}" if run_id is not None else f"experiment {run.experiment}"
        which = f" (the best {objective(run)[0]} of {of}, generation {run.generation})"
    recorded = ", ".join(f"{k}={v:.10g}" for k, v in record.metrics.items())
    out.print(
        f"wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB): run {run.id}, genome "
        f"{record.genome_id}{which}; recorded {recorded}",
        markup=False,
    )


def _the_run(
    reader: StoreReader, url: str, run_id: int | None, experiment: str | None, *, best: bool
) -> RunRecord:
    """The run to replay from: ``--run``, or the only run (of ``--experiment``), or with
    ``best`` the best run of ``--experiment`` (or of the database's only experiment)."""
    exp = None if experiment is None else reader.experiment(experiment)
    if run_id is not None:
        run = reader.run(run_id)
        if exp is not None and run.experiment_id != exp.id:
            raise fail(
                f"run {run.id} is a run of experiment {run.experiment}, not of {exp.name} "
                "(see: evoplat status)"
            )
        if best and run.generation is None:
            raise fail(
                f"run {run.id} has recorded no generation yet, so it has no best genome "
                "(see: evoplat status)"
            )
        return run
    if best and exp is None:
        experiments = reader.experiments()
        if len(experiments) > 1:
            raise fail(
                f"{url} holds {len(experiments)} experiments: give --experiment NAME_OR_ID "
                "or --run RUN_ID with --best (see: evoplat status)"
            )
        exp = experiments[0] if experiments else None
    runs = reader.runs(None if exp is None else exp.id)
    if not runs:
        raise fail(f"no runs in {url} (start one with: evoplat run JOB.toml)")
    if best:
        assert exp is not None  # a run belongs to an experiment
        goals = sorted({objective(r)[:2] for r in runs})
        if len(goals) > 1:
            names = ", ".join(f"{name} ({goal})" for name, goal in goals)
            raise fail(
                f"the runs of experiment {exp.name} optimise different first objectives "
                f"({names}), so none is best of all: give --run RUN_ID (see: evoplat status)"
            )
        chosen = best_run(runs)
        if chosen is None:
            raise fail(
                f"no run of experiment {exp.name} has recorded a generation yet, so there is "
                "no best genome (see: evoplat status)"
            )
        return chosen
    if len(runs) > 1:
        where = url if exp is None else f"experiment {exp.name}"
        raise fail(
            f"{where} holds {len(runs)} runs and genome ids are per run: give "
            "--run RUN_ID (see: evoplat status)"
        )
    return runs[0]
