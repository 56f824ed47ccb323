"""``status`` and ``show``: what is in a run database."""

from __future__ import annotations

import json
import math
import time
from typing import Annotated, Any

import typer
from rich.table import Table

from evoplat.cli._common import (
    DbOption,
    JsonOption,
    cli_errors,
    open_db,
    out,
    print_json,
)
from evoplat.driver import holder_is_dead
from evoplat.families import decode_stored
from evoplat.jobs import ResolvedRun
from evoplat.records import RunRecord


def effective_status(run: RunRecord, now: float | None = None) -> str:
    """A ``running`` run whose driver is gone (dead on this host, or lease expired) is
    reported as ``interrupted``: that is what it is, and ``evoplat resume`` will take it."""
    if run.status != "running":
        return run.status
    now = time.time() if now is None else now
    if run.lease_expires_at is not None and run.lease_expires_at < now:
        return "interrupted"
    if run.lease_owner and holder_is_dead(run.lease_owner):
        return "interrupted"
    return "running"


def primary(run: RunRecord) -> tuple[str, float | None]:
    """The run's first objective and its best value in the last recorded generation."""
    name = ResolvedRun.of(run).primary
    value = (run.summary or {}).get(f"best_{name}")
    return name, value


def run_json(run: RunRecord, now: float | None = None) -> dict[str, Any]:
    """A run as JSON; ``now`` (the store's clock) judges whether its lease expired."""
    metric, best = primary(run)
    return {
        "run_id": run.id,
        "experiment": run.experiment,
        "experiment_id": run.experiment_id,
        "status": effective_status(run, now),
        "generation": run.generation,
        "generations": run.generations,
        "point": run.point,
        "replicate": run.replicate,
        "seed": run.seed,
        "objective": metric,
        f"best_{metric}": best,
        "held_by": run.lease_owner,
        "error": run.error,
    }


@cli_errors
def status(
    db: DbOption = None,
    json_: JsonOption = False,
    experiment: Annotated[
        str | None,
        typer.Option("--experiment", help="Only this experiment (name or id).", show_default=False),
    ] = None,
) -> None:
    """Experiments and runs: status, generation, best value of the first objective."""
    store = open_db(db, read_only=True)
    try:
        with store.snapshot() as reader:
            exps = [reader.experiment(experiment)] if experiment else reader.experiments()
            runs = {e.id: reader.runs(e.id) for e in exps}
        now = store.clock()  # the clock leases are judged by
    finally:
        store.close()
    if json_:
        print_json([run_json(r, now) for e in exps for r in runs[e.id]])
        return
    if not exps:
        out.print(
            f"no experiments in {store.url} (start one with: evoplat run JOB.toml)", markup=False
        )
        return
    for e in exps:
        table = Table(title=f"{e.name} (experiment {e.id})", title_justify="left")
        for col in ("run", "point", "rep", "status", "generation", "best"):
            table.add_column(col)
        counts: dict[str, int] = {}
        for r in runs[e.id]:
            st = effective_status(r, now)
            counts[st] = counts.get(st, 0) + 1
            metric, best = primary(r)
            gen = "-" if r.generation is None else str(r.generation)
            point = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in r.point.items()) or "-"
            best_text = "-" if best is None or not math.isfinite(best) else f"{metric} {best:.10g}"
            table.add_row(
                str(r.id), point, str(r.replicate), st, f"{gen}/{r.generations}", best_text
            )
        out.print(table)
        out.print(
            "  " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) + f"  ({store.url})",
            markup=False,
        )


@cli_errors
def show(
    run_id: Annotated[int, typer.Argument(help="The run's id (see: evoplat status).")],
    db: DbOption = None,
    json_: JsonOption = False,
) -> None:
    """A run's parameters, progress and best genome (in its family's JSON form)."""
    store = open_db(db, read_only=True)
    try:
        with store.snapshot() as reader:
            run = reader.run(run_id)
            best = None
            if run.generation is not None:
                rows = [
                    row
                    for row in reader.generation_rows([run.id])
                    if row.generation == run.generation
                ]
                best_id = rows[0].best_genome_id
                best = reader.genomes(run.id, [best_id])[0]
        now = store.clock()
    finally:
        store.close()
    resolved = ResolvedRun.of(run)
    family, fparams = resolved.family, resolved.family_params
    info = run_json(run, now)
    info["params"] = run.params
    info["summary"] = run.summary
    if best is not None:
        info["best_genome"] = {
            "genome_id": best.genome_id,
            "local_id": best.local_id,
            "birth_generation": best.birth_generation,
            "operator": best.operator,
            "metrics": best.metrics,
            "genome": family.to_json(
                decode_stored(
                    family,
                    best.data,
                    fparams,
                    url=store.url,
                    run_id=run.id,
                    genome_id=best.genome_id,
                ),
                fparams,
            ),
        }
    if json_:
        print_json(info)
        return
    out.print(
        f"run {run.id} of experiment {run.experiment}: {info['status']}, generation "
        f"{'-' if run.generation is None else run.generation}/{run.generations}",
        markup=False,
    )
    out.print(
        f"seed {run.seed}, replicate {run.replicate}, point {run.point or '{}'}", markup=False
    )
    for table in ("family", "algorithm"):
        params = ", ".join(f"{k}={v}" for k, v in run.params[table].items())
        out.print(f"{table}: {params}", markup=False)
    if run.summary:
        out.print(
            "last generation: " + ", ".join(f"{k}={v:.10g}" for k, v in run.summary.items()),
            markup=False,
        )
    if best is not None:
        out.print(
            f"best genome {best.genome_id} (born in generation {best.birth_generation} by "
            f"{best.operator}): " + ", ".join(f"{k}={v:.10g}" for k, v in best.metrics.items()),
            markup=False,
        )
        out.print(json.dumps(info["best_genome"]["genome"]), markup=False)
    if run.error:
        out.print(f"error: {run.error}", markup=False)
