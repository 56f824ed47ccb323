"""The dashboard's JSON: experiments with progress, a run's generations, one generation's
population and front with the best genome's ancestry. Each answer is read in one snapshot."""

from __future__ import annotations

import hashlib
import math
from typing import Any, TypeVar, cast

from evoplat.jobs import ResolvedRun
from evoplat.records import RunRecord
from evoplat.store import TABLE_COLUMNS, StatusTotals, Store, loads

T = TypeVar("T")


def clean(value: T) -> T:
    """``value`` with NaN and infinities as ``None`` (JSON has neither), same shape."""
    return cast(T, _clean(value))


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


RUNS_PER_PAGE = 500
"""Runs per page of an experiment's runs (its table, and its report's views when it has more)."""


def _progress(totals: list[StatusTotals]) -> dict[str, Any]:
    done = sum(t.generations_recorded for t in totals)
    total = sum(t.generations_total for t in totals)
    return {
        "runs": sum(t.runs for t in totals),
        "statuses": {t.status: t.runs for t in totals},
        "generations_recorded": done,
        "generations_total": total,
        "fraction": done / total if total else 0.0,
    }


def experiments(store: Store) -> list[dict[str, Any]]:
    """Every experiment, oldest first, with its progress (totalled by the database: a few
    rows per experiment, whatever its number of runs)."""
    with store.snapshot() as reader:
        out = []
        for exp in reader.experiments():
            first = reader.run_page(exp.id, 0, 1)
            out.append(
                {
                    "id": exp.id,
                    "name": exp.name,
                    "family": first[0].setup().family if first else None,
                    "created_at": exp.created_at,
                    **_progress(reader.run_totals(exp.id)),
                }
            )
        return out


def version(store: Store, experiment_id: int) -> str:
    """Changes whenever a generation is recorded or a run changes status (the pages poll it):
    a digest of the runs' totals per status, the same size however many runs there are."""
    with store.snapshot() as reader:
        totals = reader.run_totals(experiment_id)
    return hashlib.sha256(repr(totals).encode()).hexdigest()[:32]


def pages(runs: int) -> int:
    """How many pages ``runs`` runs take (at least one)."""
    return max(1, -(-runs // RUNS_PER_PAGE))


def page_of_runs(store: Store, experiment_id: int, page: int) -> tuple[list[RunRecord], int]:
    """The runs on page ``page`` (1: the first) of an experiment, and how many runs it has."""
    with store.snapshot() as reader:
        total = sum(t.runs for t in reader.run_totals(experiment_id))
        runs = reader.run_page(experiment_id, (page - 1) * RUNS_PER_PAGE, RUNS_PER_PAGE)
    return runs, total


def runs_of(store: Store, experiment_id: int, page: int = 1) -> tuple[list[dict[str, Any]], int]:
    """A page of the runs of an experiment - id, grid point, replicate, status, progress,
    best value - and how many runs it has."""
    runs, total = page_of_runs(store, experiment_id, page)
    out = []
    for r in runs:
        resolved = ResolvedRun.of(r)
        out.append(
            {
                "id": r.id,
                "point": r.point,
                "replicate": r.replicate,
                "status": r.status,
                "generation": r.generation,
                "generations": r.generations,
                "objective": resolved.primary,
                "best": (r.summary or {}).get(f"best_{resolved.primary}"),
            }
        )
    return clean(out), total


def run(store: Store, run_id: int) -> dict[str, Any]:
    """A run, its objectives and its summary per recorded generation, and its failures."""
    with store.snapshot() as reader:
        record = reader.run(run_id)
        rows = list(reader.generation_rows([run_id]))
        failures = [
            dict(zip(TABLE_COLUMNS["failures"], row, strict=True))
            for row in reader.rows("failures", [run_id])
        ]
    resolved = ResolvedRun.of(record)
    return clean(
        {
            "id": record.id,
            "experiment": record.experiment,
            "experiment_id": record.experiment_id,
            "status": record.status,
            "point": record.point,
            "replicate": record.replicate,
            "seed": str(record.seed),  # 64 bits: more than a JavaScript number holds exactly
            "generation": record.generation,
            "generations": record.generations,
            "objectives": list(resolved.objectives),
            "goals": {o: resolved.family.metric(o).goal for o in resolved.objectives},
            "history": [
                {
                    "generation": row.generation,
                    "front_size": row.front_size,
                    "best_genome_id": row.best_genome_id,
                    **loads(row.summary),
                }
                for row in rows
            ],
            "failures": failures,
        }
    )


def generation(store: Store, run_id: int, number: int) -> dict[str, Any]:
    """One generation of a run: every member with its metrics (and whether it is on the
    front), and the best genome with its genome and its ancestry (initial genome first)."""
    with store.snapshot() as reader:
        record = reader.run(run_id)
        population, front, best_id = reader.members(run_id, number)
        genomes = {g.genome_id: g for g in reader.genomes(run_id, population)}
        chain = list(reversed(reader.ancestry(run_id, best_id)))
    resolved = ResolvedRun.of(record)
    best = chain[-1]
    on_front = set(front)
    return clean(
        {
            "run_id": run_id,
            "generation": number,
            "objectives": list(resolved.objectives),
            "members": [
                {
                    "genome_id": gid,
                    "front": gid in on_front,
                    "operator": genomes[gid].operator,
                    "birth_generation": genomes[gid].birth_generation,
                    **genomes[gid].metrics,
                }
                for gid in population
            ],
            "best": {
                "genome_id": best.genome_id,
                "metrics": best.metrics,
                "genome": resolved.family.to_json(
                    resolved.family.decode(best.data, resolved.family_params),
                    resolved.family_params,
                ),
                "replay": resolved.family.replayable,
            },
            "ancestry": [
                {
                    "genome_id": g.genome_id,
                    "birth_generation": g.birth_generation,
                    "operator": g.operator,
                    **{o: g.metrics.get(o) for o in resolved.objectives},
                }
                for g in chain
            ],
        }
    )
