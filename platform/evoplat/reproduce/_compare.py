"""Comparing a recorded run with an original server's logs."""

from __future__ import annotations

from dataclasses import dataclass

from evoplat.jobs import ResolvedRun
from evoplat.reproduce._files import BestLog, LoggedGenome
from evoplat.reproduce._translate import dialect_of
from evoplat.store import Store


@dataclass(frozen=True)
class Difference:
    """The first generation where the replay and the original's files disagree."""

    generation: int
    what: str
    original: tuple[LoggedGenome, ...]
    replay: tuple[LoggedGenome, ...]
    member: int | None = None
    """For a front or population: the first member (from 1) that differs; ``original`` and
    ``replay`` then hold that member only."""
    members: tuple[int, int] | None = None
    """For a front or population: how many members the original and the replay have."""

    def describe(self) -> str:
        def text(gs: tuple[LoggedGenome, ...]) -> str:
            if not gs:
                return "nothing recorded"
            return "; ".join(
                f"score {g.score} id {g.local_id} genome {' '.join(map(str, g.values))}" for g in gs
            )

        what = self.what
        if self.member is not None and self.members is not None:
            theirs, ours = self.members
            sizes = f"{theirs} members" if theirs == ours else f"{theirs} members against {ours}"
            what = f"{what}, member {self.member}; {sizes}"
        return (
            f"generation {self.generation} differs ({what}): the original has "
            f"{text(self.original)} - evoplat has {text(self.replay)}"
        )


def _key(g: LoggedGenome) -> tuple[str, int, tuple[int, ...]]:
    return (g.score, g.local_id, g.values)


class _Replay:
    """The recorded run in the log's terms (score as printed, original id, logged values)."""

    def __init__(self, store: Store, run_id: int):
        self.store, self.run_id = store, run_id
        run = store.run(run_id)
        resolved = ResolvedRun.of(run)
        self.family, self.fparams = resolved.family, resolved.family_params
        self.dialect = dialect_of(resolved.setup.family)

    def logged(self, generation: int, genome_ids: list[int]) -> tuple[LoggedGenome, ...]:
        by_id = {g.genome_id: g for g in self.store.genomes(self.run_id, genome_ids)}
        out = []
        for genome_id in genome_ids:
            g = by_id[genome_id]
            genome_json = self.family.to_json(
                self.family.decode(g.data, self.fparams), self.fparams
            )
            out.append(
                LoggedGenome(
                    generation,
                    self.dialect.score_text(g.metrics, self.fparams),
                    g.local_id,
                    self.dialect.values(genome_json),
                )
            )
        return tuple(out)

    def members(self, table: str) -> dict[int, list[int]]:
        """generation -> genome ids of the population or the front, in order."""
        found: dict[int, list[int]] = {}
        rows = (
            self.store.population_rows([self.run_id])
            if table == "population"
            else self.store.front_rows([self.run_id])
        )
        for row in rows:
            found.setdefault(row.generation, []).append(row.genome_id)
        return found


def replay_lines(store: Store, run_id: int) -> dict[int, LoggedGenome]:
    """The recorded run's best individual per generation, in the log's terms."""
    replay = _Replay(store, run_id)
    best = {row.generation: row.best_genome_id for row in store.generation_rows([run_id])}
    return {g: replay.logged(g, [gid])[0] for g, gid in best.items()}


def compare_run(
    store: Store,
    run_id: int,
    log: BestLog,
    fronts: dict[int, tuple[LoggedGenome, ...]] | None = None,
    populations: dict[int, tuple[LoggedGenome, ...]] | None = None,
) -> Difference | None:
    """The first difference between the run and the original's files, or ``None`` if every
    logged generation matches: the best individual (score as printed, id, genome) and, where
    front or population logs are given, every member in order."""
    ours = replay_lines(store, run_id)
    replay = _Replay(store, run_id)
    member_logs = [
        ("Pareto front", "fronts", fronts or {}),
        ("population", "population", populations or {}),
    ]
    recorded = {table: replay.members(table) for _what, table, logs in member_logs if logs}
    generations = sorted(
        {line.generation for line in log.lines}.union(*(logs for _w, _t, logs in member_logs))
    )
    by_generation = {line.generation: line for line in log.lines}
    for generation in generations:
        line = by_generation.get(generation)
        if line is not None:
            mine = ours.get(generation)
            if mine is None or _key(mine) != _key(line):
                return Difference(generation, "best individual", (line,), (mine,) if mine else ())
        for what, table, logs in member_logs:
            if generation not in logs:
                continue
            theirs = logs[generation]
            mine_members = replay.logged(generation, recorded[table].get(generation, []))
            if [_key(g) for g in mine_members] != [_key(g) for g in theirs]:
                first = next(
                    i
                    for i in range(max(len(theirs), len(mine_members)))
                    if i >= len(theirs)
                    or i >= len(mine_members)
                    or _key(theirs[i]) != _key(mine_members[i])
                )
                return Difference(
                    generation,
                    what,
                    theirs[first : first + 1],
                    mine_members[first : first + 1],
                    member=first + 1,
                    members=(len(theirs), len(mine_members)),
                )
    return None
