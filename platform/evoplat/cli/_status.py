"""``status`` and ``show``: what is in a run database."""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table
from rich.text import Text

from evoplat._names import visible
from evoplat.cli._common import (
    DbOption,
    JsonOption,
    by_status,
    cli_errors,
    open_db,
    out,
    print_json,
)

if TYPE_CHECKING:
    from evoplat.records import ExperimentRecord, RunRecord
    from evoplat.store import StoreReader

# The driver, the families and the job resolution are imported by the functions that use
# them, so that `evoplat status` on a small database starts at once.


def effective_status(run: RunRecord, now: float | None = None) -> str:
    """A ``running`` run whose driver is gone (dead on this host, or lease expired) is
    reported as ``interrupted``: that is what it is, and ``evoplat resume`` will take it."""
    if run.status != "running":
        return run.status
    now = time.time() if now is None else now
    if run.lease_expires_at is not None and run.lease_expires_at < now:
        return "interrupted"
    from evoplat.driver import holder_is_dead

    if run.lease_owner and holder_is_dead(run.lease_owner):
        return "interrupted"
    return "running"


def objective(run: RunRecord) -> tuple[str, str, float | None]:
    """The run's first objective, its goal (``"min"`` or ``"max"``) and its best value in
    the last recorded generation (``None`` before generation 0)."""
    from evoplat.jobs import ResolvedRun

    resolved = ResolvedRun.of(run)
    name = resolved.primary
    return name, resolved.goal, (run.summary or {}).get(f"best_{name}")


def primary(run: RunRecord) -> tuple[str, float | None]:
    """The run's first objective and its best value in the last recorded generation."""
    name, _goal, value = objective(run)
    return name, value


def best_run(runs: Sequence[RunRecord]) -> RunRecord | None:
    """Of some runs that share their first objective, the one whose best genome in its last
    recorded generation is best by that objective's goal (a run whose value is not a finite
    number counts as worst; on a tie the smaller run id wins); ``None`` if none of them has
    recorded a generation."""
    ranked: list[tuple[bool, float, int, RunRecord]] = []
    for run in runs:
        if run.generation is None:
            continue
        _name, goal, value = objective(run)
        finite = value is not None and math.isfinite(value)
        score = (value if goal == "min" else -value) if value is not None and finite else 0.0
        ranked.append((not finite, score, run.id, run))
    return min(ranked, key=lambda item: item[:3])[3] if ranked else None


def best_genome_id(reader: StoreReader, run: RunRecord) -> int | None:
    """The id of the run's best genome in its last recorded generation, as its algorithm
    chose it (the one ``evoplat show`` reports); ``None`` before generation 0."""
    if run.generation is None:
        return None
    return reader.members(run.id, run.generation)[2]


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
    per_run: Annotated[
        bool,
        typer.Option(
            "--runs", help="One row per run instead of one per grid point (--json is per run)."
        ),
    ] = False,
) -> None:
    """Experiments by grid point: runs by status, progress, and the best and mean value of
    the first objective (--runs: one row per run)."""
    # The listing reader: the database's driver alone, no SQLAlchemy (a small database's
    # status takes less time than importing it would).
    from evoplat.store import read_listing

    listing = read_listing(db, experiment or None)
    exps, runs, now = listing.experiments, listing.runs, listing.clock
    if json_:
        # One object per run, with or without --runs: scripts read it.
        print_json([run_json(r, now) for e in exps for r in runs[e.id]])
        return
    if not exps:
        out.print(
            f"no experiments in {listing.url} (start one with: evoplat run JOB.toml)",
            markup=False,
        )
        return
    for e in exps:
        statuses = {r.id: effective_status(r, now) for r in runs[e.id]}
        table = (
            _run_table(e, runs[e.id], statuses)
            if per_run
            else _point_table(e, runs[e.id], statuses)
        )
        out.print(table)
        out.print(f"  {_counts(statuses.values())}  ({listing.url})", markup=False)


def _counts(statuses: Iterable[str]) -> str:
    return by_status(Counter(statuses))


def _text(value: str) -> Text:
    """A cell as text, never markup: a name or a parameter's value may hold ``[...]``, which
    rich would read as a style or a link (``[/]`` alone stops the table with an error)."""
    return Text(visible(value))


def _title(exp: ExperimentRecord) -> Text:
    return Text(visible(f"{exp.name} (experiment {exp.id})"), style="table.title")


def _point_text(point: dict[str, Any]) -> str:
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in point.items()) or "-"


def _value_text(metric: str, value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{metric} {value:.10g}"


def _run_table(exp: ExperimentRecord, runs: list[RunRecord], statuses: dict[int, str]) -> Table:
    table = Table(title=_title(exp), title_justify="left")
    for col in ("run", "point", "rep", "status", "generation", "best"):
        table.add_column(col)
    for r in runs:
        metric, best = primary(r)
        gen = "-" if r.generation is None else str(r.generation)
        table.add_row(
            *map(
                _text,
                (
                    str(r.id),
                    _point_text(r.point),
                    str(r.replicate),
                    statuses[r.id],
                    f"{gen}/{r.generations}",
                    _value_text(metric, best),
                ),
            )
        )
    return table


def _point_table(exp: ExperimentRecord, runs: list[RunRecord], statuses: dict[int, str]) -> Table:
    table = Table(title=_title(exp), title_justify="left")
    for col in ("point", "runs", "progress", "best", "mean"):
        table.add_column(col)
    points: dict[int, list[RunRecord]] = {}
    for r in runs:
        points.setdefault(r.point_index, []).append(r)
    for _index, part in sorted(points.items()):
        # Generation 0 counts: a run of G generations records G + 1.
        done = sum(0 if r.generation is None else r.generation + 1 for r in part)
        total = sum(r.generations + 1 for r in part)
        metric = primary(part[0])[0]
        best = best_run(part)
        values = [v for v in (primary(r)[1] for r in part) if v is not None and math.isfinite(v)]
        mean = "-"
        if values:
            mean = f"{math.fsum(values) / len(values):.6g}"
            if len(values) < len(part):
                mean += f" ({len(values)} of {len(part)} runs)"
        table.add_row(
            *map(
                _text,
                (
                    _point_text(part[0].point),
                    _counts(statuses[r.id] for r in part),
                    f"{done}/{total} ({100 * done // total}%)",
                    "-" if best is None else _value_text(metric, primary(best)[1]),
                    mean,
                ),
            )
        )
    return table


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
            best_id = best_genome_id(reader, run)
            best = None if best_id is None else reader.genomes(run.id, [best_id])[0]
        now = store.clock()
    finally:
        store.close()
    from evoplat.families import decode_stored
    from evoplat.jobs import ResolvedRun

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
        visible(
            f"run {run.id} of experiment {run.experiment}: {info['status']}, generation "
            f"{'-' if run.generation is None else run.generation}/{run.generations}"
        ),
        markup=False,
    )
    out.print(
        visible(f"seed {run.seed}, replicate {run.replicate}, point {run.point or '{}'}"),
        markup=False,
    )
    for table in ("family", "algorithm"):
        params = ", ".join(f"{k}={v}" for k, v in run.params[table].items())
        out.print(visible(f"{table}: {params}"), markup=False)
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
