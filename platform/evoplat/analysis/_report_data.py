"""What a report shows, read from a run database in one snapshot.

Big databases stay quick: generations are read every ``every``-th one (and each run's last)
as the database selects them, fronts only for each run's last generation, and genomes only for
those fronts and the best genomes' ancestries; no table is read whole.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from evoplat._shell import shell_quote
from evoplat.analysis._conditions import (
    By,
    condition_labels,
    default_generations,
    final_values,
    group_keys,
    numeric_columns,
)
from evoplat.analysis._frames import (
    ExperimentRef,
    Source,
    _reader,
    final_fronts_table,
    generations_table,
    lineages_table,
    runs_table,
    selected_runs,
)
from evoplat.errors import InputError
from evoplat.jobs import ResolvedRun
from evoplat.records import ExperimentRecord, GenomeRecord, RunRecord
from evoplat.store import TABLE_COLUMNS, StoreReader

POINTS_PER_CURVE = 300
"""At most about this many generations per run are read for the time series (by default)."""

ROWS_READ = 300_000
"""...and at most about this many generation rows in all (a sweep of thousands of runs gets
fewer points per curve: its curves are means over many runs, and stay smooth)."""


@dataclass(frozen=True)
class AncestryStep:
    """One genome on the way from an initial genome to a best genome."""

    genome_id: int
    birth_generation: int
    operator: str
    metrics: dict[str, float]
    change: dict[str, float]
    """Each objective's change from the parent (empty for the initial genome)."""


@dataclass(frozen=True)
class BestGenome:
    """A condition's best genome: the best final genome over its runs."""

    group: str
    run_id: int
    genome_id: int
    generation: int
    metrics: dict[str, float]
    genome: dict[str, Any]
    ancestry: tuple[AncestryStep, ...]
    """Initial genome first."""
    replay: str | None
    """The command that replays it (families with a replay page), ready to paste."""


@dataclass
class ReportData:
    """Everything a report draws."""

    experiment: ExperimentRecord
    url: str
    runs: pd.DataFrame
    generations: pd.DataFrame
    every: int
    by: list[str]
    labels: pd.Series
    groups: list[str]
    objectives: tuple[str, ...]
    goals: dict[str, str]
    family: str
    at: list[int]
    genomes: int
    fronts: pd.DataFrame
    lineages: pd.DataFrame
    failures: pd.DataFrame
    best: list[BestGenome] = field(default_factory=list)
    seconds: float = 0.0

    def objective_column(self, objective: str) -> str:
        """The generations column that tracks an objective (its best genome's value)."""
        return f"best_{objective}"

    @property
    def other_columns(self) -> list[str]:
        """The numeric summary columns that are not objectives: what the family and the
        algorithm summarise (Arrowbot's mu, GRN's Q and density, assembly's components...)."""
        skip = {self.objective_column(o) for o in self.objectives}
        skip |= {"population_size", "children", "front_size"}
        return [c for c in numeric_columns(self.generations) if c not in skip]


def read_report(
    source: Source,
    experiment: ExperimentRef,
    *,
    by: By = None,
    at: list[int] | None = None,
    every: int | None = None,
    url: str = "",
    run_ids: Sequence[int] | None = None,
) -> ReportData:
    """Read what the report of ``experiment`` needs (one snapshot).

    Args:
        run_ids: only these runs of it (default: all; the dashboard shows a page at a time).
        by: the conditions' keys (default: every swept key, one condition per grid point).
        at: the generations of the sweep panels and comparisons (default: three, evenly
            spaced up to the last generation every run reached).
        every: read every ``every``-th generation for the time series (default: about
            :data:`POINTS_PER_CURVE` per run).
    """
    start = time.perf_counter()
    with _reader(source) as reader:
        records = selected_runs(reader, experiment, run_ids)
        if not records:
            raise InputError(f"experiment {experiment} has no runs")
        exp = reader.experiment(records[0].experiment_id)
        runs = runs_table(records)
        keys = group_keys(runs, by)
        labels = condition_labels(runs, keys)
        longest = max(r.generations for r in records)
        total = sum(r.generations + 1 for r in records)
        step = every or max(1, math.ceil(longest / POINTS_PER_CURVE), math.ceil(total / ROWS_READ))
        ids = [r.id for r in records]
        generations = generations_table(reader, ids, every=step)
        if at is None:
            at = default_generations(generations)
        bad = [g for g in at if g % step and g not in set(generations["generation"])]
        if bad:
            raise InputError(
                f"--at {bad[0]}: only every {step} generations are read (give generations "
                f"that are multiples of {step}, or --every 1)"
            )
        resolved = ResolvedRun.of(records[0])
        objectives = resolved.objectives
        goals: dict[str, str] = {o: resolved.family.metric(o).goal or "min" for o in objectives}
        data = ReportData(
            experiment=exp,
            url=url,
            runs=runs,
            generations=generations,
            every=step,
            by=keys,
            labels=labels,
            groups=sorted(set(labels.tolist())),
            objectives=objectives,
            goals=goals,
            family=resolved.setup.family,
            at=list(at),
            genomes=reader.genome_count(ids),
            fronts=_labelled(final_fronts_table(reader, ids), labels),
            lineages=_labelled(lineages_table(reader, ids), labels),
            failures=pd.DataFrame(
                list(reader.rows("failures", ids)), columns=list(TABLE_COLUMNS["failures"])
            ),
        )
        if not generations.empty:
            data.best = _best_genomes(reader, data, {r.id: r for r in records})
    data.seconds = time.perf_counter() - start
    return data


def _labelled(frame: pd.DataFrame, labels: pd.Series) -> pd.DataFrame:
    if "run_id" in frame.columns:
        frame = frame.assign(group=frame["run_id"].map(labels))
    return frame


def _best_genomes(
    reader: StoreReader, data: ReportData, runs: dict[int, RunRecord]
) -> list[BestGenome]:
    primary = data.objectives[0]
    column = data.objective_column(primary)
    if column not in data.generations.columns:
        return []
    final = final_values(data.generations, data.runs, metric=column, by=data.by)
    last = data.generations.sort_values("generation").groupby("run_id").tail(1)
    best_id = last.set_index("run_id")["best_genome_id"]
    out = []
    for group, part in final.groupby("group", sort=True):
        part = part.dropna(subset=["value"])
        if part.empty:
            continue
        pick = part["value"].idxmin() if data.goals[primary] == "min" else part["value"].idxmax()
        row = part.loc[pick]
        run = runs[int(row["run_id"])]
        genome_id = int(best_id[run.id])
        chain = list(reversed(reader.ancestry(run.id, genome_id)))
        out.append(_best(str(group), run, chain, int(row["generation"]), data))
    return out


def _best(
    group: str, run: RunRecord, chain: list[GenomeRecord], generation: int, data: ReportData
) -> BestGenome:
    resolved = ResolvedRun.of(run)
    best = chain[-1]
    genome = resolved.family.to_json(
        resolved.family.decode(best.data, resolved.family_params), resolved.family_params
    )
    steps = []
    previous: GenomeRecord | None = None
    for g in chain:
        change = (
            {}
            if previous is None
            else {
                o: g.metrics[o] - previous.metrics[o]
                for o in data.objectives
                if o in g.metrics and o in previous.metrics
            }
        )
        steps.append(AncestryStep(g.genome_id, g.birth_generation, g.operator, g.metrics, change))
        previous = g
    replay = None
    if resolved.family.replayable:
        db = f" --db {shell_quote(data.url)}" if data.url else ""
        replay = f"evoplat replay {best.genome_id} --run {run.id}{db}"
    return BestGenome(
        group=group,
        run_id=run.id,
        genome_id=best.genome_id,
        generation=generation,
        metrics=best.metrics,
        genome=genome,
        ancestry=tuple(steps),
        replay=replay,
    )
