"""Comparing a recorded run with an original best-individual log."""

from __future__ import annotations

from dataclasses import dataclass

from evoplat.families import load_family
from evoplat.reproduce._files import BestLog, LoggedGenome, afpr
from evoplat.reproduce._translate import logged_values
from evoplat.store import Store


@dataclass(frozen=True)
class Difference:
    """The first generation where the replay and the log disagree."""

    generation: int
    original: LoggedGenome
    replay: LoggedGenome | None

    def describe(self) -> str:
        def text(g: LoggedGenome | None) -> str:
            if g is None:
                return "nothing recorded"
            return f"score {g.score} id {g.local_id} genome {' '.join(map(str, g.values))}"

        return (
            f"generation {self.generation} differs: the original's best has "
            f"{text(self.original)}; evoplat's has {text(self.replay)}"
        )


def replay_lines(store: Store, run_id: int) -> dict[int, LoggedGenome]:
    """The recorded run's best individual per generation, in the log's terms."""
    run = store.run(run_id)
    family = load_family(run.params["family"]["name"])
    fparams = family.resolve({k: v for k, v in run.params["family"].items() if k != "name"})
    best = {int(row[1]): int(row[5]) for row in store.rows("generations", [run_id])}  # type: ignore[call-overload]
    genomes = {g.genome_id: g for g in store.genomes(run_id, sorted(set(best.values())))}
    out = {}
    for generation, genome_id in best.items():
        g = genomes[genome_id]
        evaluation = -g.metrics["error"]
        score = float("%.10e" % evaluation)
        values = logged_values(family.to_json(family.decode(g.data, fparams), fparams))
        out[generation] = LoggedGenome(generation, afpr(score), g.local_id, values)
    return out


def compare_run(store: Store, run_id: int, log: BestLog) -> Difference | None:
    """The first difference between the run and the log, or ``None`` if all logged
    generations match (score text, id and genome of the best individual)."""
    ours = replay_lines(store, run_id)
    for line in sorted(log.lines, key=lambda x: x.generation):
        mine = ours.get(line.generation)
        if mine is None or (mine.score, mine.local_id, mine.values) != (
            line.score,
            line.local_id,
            line.values,
        ):
            return Difference(line.generation, line, mine)
    return None
