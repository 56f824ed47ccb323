"""The work units every executor runs: plain functions, no Ray, no store.

* :func:`evaluate_genomes` - evaluate a chunk of one generation (costly families).
* :func:`advance_runs` - run several generations of several runs, evaluating the runs' genomes
  together in lockstep batches (cheap families, where a Ray round trip per generation would
  cost more than the generation).
* :func:`probe_cost` - measure what one evaluation batch costs, to choose between them.

Each takes an optional ``stop`` flag; run in the submitter's process (the inline executor) they
check it between steps and raise :class:`Stopped` once it is set, so that SIGTERM does not wait
for a long task. On Ray the driver cancels the task instead.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from evoplat.algorithms import DefaultStream
from evoplat.execution._cache import PROCESS_CACHE
from evoplat.execution._guard import GenomeFailure, evaluate_guarded
from evoplat.execution._program import RunProgram, RunState
from evoplat.families import Family, Metrics, evaluate, load_family
from evoplat.records import GenerationRecord

PROBE_SECONDS = 2.0
"""The probe times ever larger batches (1, 2, 4, ... genomes) until one is the whole population
or together they took this long, and scales the last batch's time to the population: a costly
family's probe costs seconds, not a generation on one worker."""


class Stopped(Exception):
    """The ``stop`` flag was set: the work unit was abandoned and has no result."""


def _check(stop: Callable[[], bool] | None) -> None:
    if stop is not None and stop():
        raise Stopped


def worker_name() -> str:
    """``host:pid`` of the process running a task."""
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass(frozen=True)
class EvaluationResult:
    """Metrics of a chunk, in order, and what it cost."""

    metrics: list[Metrics]
    seconds: float
    worker: str
    evaluated: int = 0
    """How many of the genomes had to be simulated (the rest came from the memo)."""
    failures: tuple[GenomeFailure, ...] = ()
    """Failed evaluation attempts (positions in the chunk); see :mod:`._guard`."""


@dataclass(frozen=True)
class SegmentResult:
    """What :func:`advance_runs` made for one run."""

    run_id: int
    records: list[GenerationRecord]
    state: RunState
    seconds: float
    genomes: int = 0
    """Genomes the whole task made (all its runs)."""
    evaluated: int = 0
    """Of those, how many had to be simulated (the rest came from the memo)."""


def evaluate_genomes(
    family_ref: str,
    params: dict[str, Any],
    data: Sequence[bytes],
    cache: bool = True,
    attempts: int = 3,
    *,
    stop: Callable[[], bool] | None = None,
) -> EvaluationResult:
    """Decode and evaluate genomes given as the family's bytes."""
    start = time.perf_counter()
    family = load_family(family_ref)
    genomes = [family.decode(blob, params) for blob in data]
    _check(stop)
    key = (family_ref, family.evaluation_key(params))
    metrics, failures, evaluated = _evaluate(family, key, params, data, genomes, cache, attempts)
    return EvaluationResult(
        metrics, time.perf_counter() - start, worker_name(), evaluated, tuple(failures)
    )


def advance_runs(
    states: Sequence[RunState],
    generations: int,
    cache: bool = True,
    attempts: int = 3,
    *,
    stop: Callable[[], bool] | None = None,
) -> list[SegmentResult]:
    """Advance each run by up to ``generations`` generations.

    Runs whose evaluations agree (same family and evaluation parameters) are evaluated in one
    batch per generation, and genomes evaluated before (in this process) are not simulated
    again; a genome's metrics never depend on its batch, so both change speed only. A genome
    whose evaluation raises is dealt with as :mod:`._guard` says; its failed attempts are
    recorded with its generation.
    """
    start = time.perf_counter()
    made = evaluated = 0
    programs = [RunProgram.build(s) for s in states]
    records: dict[int, list[GenerationRecord]] = {p.run_id: [] for p in programs}
    for _ in range(generations):
        _check(stop)
        active = [p for p in programs if not p.finished]
        if not active:
            break
        groups: dict[tuple[Any, ...], list[RunProgram]] = {}
        for p in active:
            groups.setdefault(p.evaluation_key, []).append(p)
        for group in groups.values():
            asked = [p.ask() for p in group]
            flat = [g for genomes in asked for g in genomes]
            head = group[0]
            made += len(flat)
            use_cache = cache and head.family.cacheable
            data = [blob for p in group for blob in p.asked_data()] if use_cache else []
            metrics, failures, simulated = _evaluate(
                head.family,
                head.evaluation_key,
                head.family_params,
                data,
                flat,
                use_cache,
                attempts,
            )
            evaluated += simulated
            offset = 0
            for p, genomes in zip(group, asked, strict=True):
                size = len(genomes)
                # A failure of the joint batch is every run's; a genome's, its run's only.
                mine = [
                    f if f.position is None else replace(f, position=f.position - offset)
                    for f in failures
                    if f.position is None or offset <= f.position < offset + size
                ]
                records[p.run_id].append(p.tell(metrics[offset : offset + size], mine))
                offset += size
    seconds = time.perf_counter() - start
    return [
        SegmentResult(p.run_id, records[p.run_id], p.run_state(), seconds, made, evaluated)
        for p in programs
    ]


def _evaluate(
    family: Family[Any],
    key: tuple[Any, ...],
    params: dict[str, Any],
    data: Sequence[bytes],
    genomes: Sequence[Any],
    cache: bool,
    attempts: int,
) -> tuple[list[Metrics], list[GenomeFailure], int]:
    """(metrics, failed attempts, genomes simulated), through this process's memo if asked."""
    worker = worker_name()

    def run(batch: Sequence[Any]) -> tuple[list[Metrics], list[GenomeFailure]]:
        return evaluate_guarded(family, batch, params, attempts, worker)

    if cache and family.cacheable:
        before = PROCESS_CACHE.misses
        metrics, failures = PROCESS_CACHE.evaluate(key, data, genomes, run)
        return metrics, failures, PROCESS_CACHE.misses - before
    metrics, failures = run(genomes)
    return metrics, failures, len(genomes)


def probe_cost(
    family_ref: str,
    params: dict[str, Any],
    batch: int,
    *,
    stop: Callable[[], bool] | None = None,
) -> float:
    """Seconds one ``evaluate_batch`` of ``batch`` typical genomes takes (after a warm-up).

    Batches of 1, 2, 4, ... genomes are timed until one holds ``batch`` genomes or they took
    :data:`PROBE_SECONDS` together; then the last one's time is scaled to ``batch`` genomes.
    """
    family = load_family(family_ref)
    stream = DefaultStream.seeded(12345)
    batch = max(1, batch)
    genomes: list[Any] = []

    def typical(count: int) -> list[Any]:
        while len(genomes) < count:  # made as needed: a huge population is never made here
            _check(stop)
            genome, _ = family.initial(stream, params)
            for _ in range(3):
                genome, _ = family.mutate(genome, stream, params)
            genomes.append(genome)
        return genomes[:count]

    evaluate(family, typical(min(2, batch)), params)  # warm-up: imports, caches, clients
    size, spent = 1, 0.0
    while True:
        _check(stop)
        size = min(size, batch)
        sample = typical(size)
        start = time.perf_counter()
        evaluate(family, sample, params)
        seconds = time.perf_counter() - start
        spent += seconds
        if size == batch or spent >= PROBE_SECONDS:
            return seconds * batch / size
        size *= 2
