"""What happens when the evaluation of a genome raises (the policy of issue 5).

A batch is evaluated in one call. If that call raises, every genome of the batch is evaluated
alone, so that one bad genome cannot take the others down (a genome's metrics never depend on
its batch, so the others get exactly the values the batch would have given). A genome that
raises alone is tried again, up to ``attempts`` times in all; if every attempt raises, the
genome gets the worst value of every metric (``+inf`` for a minimised metric, ``-inf`` for a
maximised one, NaN otherwise), so selection discards it, and the run goes on. Every failed
attempt is reported (genome, attempt, worker, error) and recorded with the generation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from evoplat.families import Family, Metrics, evaluate


@dataclass(frozen=True)
class GenomeFailure:
    """One failed evaluation attempt of one genome.

    Attributes:
        position: the genome's position in the batch that was evaluated; ``None`` for the
            whole batch (its first, joint evaluation raised, before the genomes were tried
            alone).
        attempt: 1 for the first try alone, 2 for the next, ... (1 for the whole batch).
        worker: ``host:pid`` of the process that tried.
        error: one line saying what was raised.
    """

    position: int | None
    attempt: int
    worker: str
    error: str


def worst_metrics(family: Family[Any]) -> Metrics:
    """The metrics of a genome whose evaluation kept failing."""
    return {spec.name: spec.worst for spec in family.metrics}


def evaluate_guarded(
    family: Family[Any], genomes: Sequence[Any], params: dict[str, Any], attempts: int, worker: str
) -> tuple[list[Metrics], list[GenomeFailure]]:
    """Metrics of ``genomes`` (in order) and the failed attempts, under the policy above."""
    try:
        return evaluate(family, genomes, params), []
    except Exception as exc:
        if len(genomes) <= 1:
            failures = []
        else:
            failures = [
                GenomeFailure(
                    None, 1, worker, f"{one_line(exc)} (a batch of {len(genomes)}: tried alone)"
                )
            ]
    out: list[Metrics] = []
    for position, genome in enumerate(genomes):
        for attempt in range(1, max(1, attempts) + 1):
            try:
                (metrics,) = evaluate(family, [genome], params)
                break
            except Exception as exc:
                failures.append(GenomeFailure(position, attempt, worker, one_line(exc)))
        else:
            metrics = worst_metrics(family)
        out.append(metrics)
    return out, failures


def one_line(exc: BaseException) -> str:
    lines = [line for line in str(exc).strip().splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")
