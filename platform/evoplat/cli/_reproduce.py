"""``reproduce``: replay an original evolution-server run, compare it generation by generation."""

from __future__ import annotations

from collections.abc import Sized
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from evoplat.cli._common import (
    DbOption,
    JsonOption,
    NameOption,
    QuietOption,
    cli_errors,
    open_db,
    out,
    print_json,
    stop_on_signals,
)

if TYPE_CHECKING:
    from evoplat.reproduce import Difference

_SeedOption = Annotated[
    int | None,
    typer.Option(
        "--seed",
        help="The run seed (default: from the log or the file name).",
        show_default=False,
    ),
]

_SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a key of the replay job, e.g. family.dt=0.05.",
        show_default=False,
    ),
]

_FrontsOption = Annotated[
    Path | None,
    typer.Option(
        "--fronts",
        help="Folder or tar archive (e.g. paretoFronts.tgz) with the server's "
        "paretoFront_gen<G>.log files (default: the log's folder, else a paretoFronts.tgz "
        "beside the log, if there are any); their fronts are compared member by member.",
        show_default=False,
    ),
]

_PopulationsOption = Annotated[
    Path | None,
    typer.Option(
        "--populations",
        help="Folder or tar archive with the server's population[<seed>]_gen<G>.log files "
        "(default: the log's folder, if it has any); their sorted populations are compared "
        "member by member.",
        show_default=False,
    ),
]


@cli_errors
def reproduce(
    log_file: Annotated[
        Path, typer.Argument(metavar="BESTINDIVIDUAL.log", help="The original best-individual log.")
    ],
    ini_file: Annotated[
        Path, typer.Argument(metavar="EVS.INI", help="The original server's configuration.")
    ],
    db: DbOption = None,
    seed: _SeedOption = None,
    set_: _SetOption = None,
    fronts: _FrontsOption = None,
    populations: _PopulationsOption = None,
    name: NameOption = None,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run an original server's experiment again in evs-legacy mode and compare the best
    individual (score, id, genome) of every logged generation, and the logged Pareto fronts or
    populations member by member; exit 1 at the first difference.

    Understands the 2018 Arrowbot server and the 2015 GRN server (P&CC, P&TSM).

    The replay is recorded in the database like any run (experiment "reproduce-SEED").
    """
    from evoplat.cli._progress import DriverProgress
    from evoplat.driver import Driver, submit
    from evoplat.execution import InlineExecutor
    from evoplat.jobs import apply_overrides, validate_document
    from evoplat.reproduce import (
        compare_run,
        job_document,
        logs_for_replay,
        read_best_log,
        read_ini,
    )

    log = read_best_log(log_file)
    ini = read_ini(ini_file)
    front_logs, population_logs = logs_for_replay(log_file, fronts, populations)
    document = job_document(ini, log, str(ini_file), seed)
    source = f"{ini_file} (replay job)"
    spec = validate_document(apply_overrides(document, set_ or [], source), source)
    if name:
        spec = spec.renamed(name)
    store = open_db(db)
    try:
        experiment, _ = submit(store, spec)
        progress = DriverProgress(enabled=not quiet and not json_)
        driver = Driver(store, InlineExecutor(), progress=progress)
        with stop_on_signals(driver.stop), progress:
            driver.work(experiment_id=experiment.id, statuses=("queued", "interrupted"))
        (run,) = store.runs(experiment.id)
        difference = compare_run(store, run.id, log, front_logs, population_logs)
    finally:
        store.close()
    generations = len(log.lines)
    front_note = f" and {len(front_logs)} logged Pareto fronts" if front_logs else ""
    if population_logs:
        front_note += f" and {len(population_logs)} logged populations"
    if json_:
        report = _report(
            experiment.name, run.id, generations, front_logs, population_logs, difference
        )
        print_json(report)
    elif difference is None:
        out.print(
            f"reproduced: all {generations} logged generations match (best individual's score, "
            f"id and genome){front_note}; the replay is run {run.id} of experiment "
            f'"{experiment.name}"',
            markup=False,
        )
    else:
        out.print(difference.describe(), markup=False)
    if difference is not None:
        raise typer.Exit(1)


def _report(
    experiment: str,
    run_id: int,
    generations: int,
    front_logs: Sized,
    population_logs: Sized,
    difference: Difference | None,
) -> dict[str, Any]:
    """The outcome as ``--json`` prints it."""
    return {
        "experiment": experiment,
        "run_id": run_id,
        "generations_compared": generations,
        "fronts_compared": len(front_logs),
        "populations_compared": len(population_logs),
        "match": difference is None,
        "first_difference": None
        if difference is None
        else {
            "generation": difference.generation,
            "what": difference.what,
            "original": [g.__dict__ for g in difference.original],
            "replay": [g.__dict__ for g in difference.replay],
            "member": difference.member,
            "members": list(difference.members) if difference.members else None,
        },
    }
