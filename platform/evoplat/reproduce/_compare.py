"""Comparing a recorded run with an original best-individual log."""

from __future__ import annotations

from dataclasses import dataclass

from evoplat.families import load_family
from evoplat.reproduce._files import BestLog, LoggedGenome, afpr
from evoplat.reproduce._translate import logged_values
from evoplat.store import Store


@dataclass(frozen=True)
class Difference:
    """The first generation where the replay and the original's files disagree."""

    generation: int
    what: str
    original: tuple[LoggedGenome, ...]
    replay: tuple[LoggedGenome, ...]

    def describe(self) -> str:
        def text(gs: tuple[LoggedGenome, ...]) -> str:
            if not gs:
                return "nothing recorded"
            return "; ".join(
                f"score {g.score} id {g.local_id} genome {' '.join(map(str, g.values))}" for g in gs
            )

        return (
            f"generation {self.generation} differs ({self.what}): the original has "
            f"{text(self.original)} - evoplat has {text(self.replay)}"
        )


def _key(g: LoggedGenome) -> tuple[str, int, tuple[int, ...]]:
    return (g.score, g.local_id, g.values)


class _Replay:
    """The recorded run in the log's terms (score as printed, original id, logged values)."""

    def __init__(self, store: Store, run_id: int):
        self.store, self.run_id = store, run_id
        run = store.run(run_id)
        self.family = load_family(run.params["family"]["name"])
        self.fparams = self.family.resolve(
            {k: v for k, v in run.params["family"].items() if k != "name"}
        )

    def logged(self, generation: int, genome_ids: list[int]) -> tuple[LoggedGenome, ...]:
        out = []
        for g in self.store.genomes(self.run_id, genome_ids):
            score = float("%.10e" % -g.metrics["error"])
            values = logged_values(
                self.family.to_json(self.family.decode(g.data, self.fparams), self.fparams)
            )
            out.append(LoggedGenome(generation, afpr(score), g.local_id, values))
        return tuple(out)


def replay_lines(store: Store, run_id: int) -> dict[int, LoggedGenome]:
    """The recorded run's best individual per generation, in the log's terms."""
    replay = _Replay(store, run_id)
    best = {int(row[1]): int(row[5]) for row in store.rows("generations", [run_id])}  # type: ignore[call-overload]
    return {g: replay.logged(g, [gid])[0] for g, gid in best.items()}


def compare_run(
    store: Store,
    run_id: int,
    log: BestLog,
    fronts: dict[int, tuple[LoggedGenome, ...]] | None = None,
) -> Difference | None:
    """The first difference between the run and the original's files, or ``None`` if every
    logged generation matches: the best individual (score as printed, id, genome) and, where
    front logs are given, every front member in order."""
    ours = replay_lines(store, run_id)
    replay = _Replay(store, run_id)
    our_fronts: dict[int, list[int]] = {}
    if fronts:
        for _run, generation, _pos, _pop, genome_id in store.rows("fronts", [run_id]):
            our_fronts.setdefault(int(generation), []).append(int(genome_id))  # type: ignore[call-overload]
    generations = sorted({line.generation for line in log.lines} | set(fronts or {}))
    by_generation = {line.generation: line for line in log.lines}
    for generation in generations:
        line = by_generation.get(generation)
        if line is not None:
            mine = ours.get(generation)
            if mine is None or _key(mine) != _key(line):
                return Difference(generation, "best individual", (line,), (mine,) if mine else ())
        if fronts and generation in fronts:
            theirs = fronts[generation]
            mine_front = replay.logged(generation, our_fronts.get(generation, []))
            if [_key(g) for g in mine_front] != [_key(g) for g in theirs]:
                return Difference(generation, "Pareto front", theirs, mine_front)
    return None
