"""A per-process memo of evaluations: evaluation is deterministic, so a genome already
evaluated (with the same evaluation parameters) needs no second simulation.

Stochastic Pareto runs re-make the same children again and again once their front settles
(a run's children repeat 90-98% of the time in the Arrowbot experiments), so this saves most
of the evaluation work. Worker processes stay warm between tasks, and so does their memo.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import replace
from typing import Any

from evoplat.execution._guard import GenomeFailure
from evoplat.families import Metrics

MAX_ENTRIES = 250_000
"""Entries kept per process; when full, the older half is dropped."""


class EvaluationCache:
    """Metrics by (evaluation key, genome bytes)."""

    def __init__(self, max_entries: int = MAX_ENTRIES):
        self.max_entries = max_entries
        self._entries: dict[tuple[Hashable, bytes], Metrics] = {}
        self.hits = 0
        self.misses = 0

    def evaluate(
        self,
        key: Hashable,
        data: Sequence[bytes],
        genomes: Sequence[Any],
        run: Callable[[Sequence[Any]], tuple[list[Metrics], list[GenomeFailure]]],
    ) -> tuple[list[Metrics], list[GenomeFailure]]:
        """Metrics for ``genomes`` (whose bytes are ``data``), running ``run`` on the misses
        only (each distinct genome once), and the failed attempts, their positions in
        ``data``. A genome with a failed attempt is not remembered."""
        entries = self._entries
        out: list[Metrics | None] = [entries.get((key, blob)) for blob in data]
        missing: dict[bytes, list[int]] = {}
        for i, found in enumerate(out):
            if found is None:
                missing.setdefault(data[i], []).append(i)
        # A hit is a genome that is not simulated (seen before, or twice in this batch).
        self.hits += len(out) - len(missing)
        failures: list[GenomeFailure] = []
        if missing:
            firsts = [positions[0] for positions in missing.values()]
            fresh, failed = run([genomes[i] for i in firsts])
            self.misses += len(firsts)
            unsure = {f.position for f in failed if f.position is not None}
            failures = [
                f if f.position is None else replace(f, position=firsts[f.position]) for f in failed
            ]
            for index, ((blob, positions), metrics) in enumerate(
                zip(missing.items(), fresh, strict=True)
            ):
                for i in positions:
                    out[i] = metrics
                if index not in unsure:
                    entries[(key, blob)] = metrics
            if len(entries) > self.max_entries:
                for old in list(entries)[: len(entries) // 2]:
                    del entries[old]
        filled = [m for m in out if m is not None]  # every position has its metrics now
        assert len(filled) == len(out)
        return filled, failures

    def clear(self) -> None:
        self._entries.clear()


PROCESS_CACHE = EvaluationCache()
"""The memo of this process (each Ray worker has its own)."""
