"""A stand-in for the original evolution server, written from arrowbot-replay.md alone.

It makes every draw and id of the spec in order with numpy's legacy RandomState, in plain
Python loops, and writes the original's files: ``evs.ini`` and ``bestIndividual<seed>.log``
(header lines, then ``generation score id morphology... controller...`` per generation, the
score printed with the original's ``afpr``), and ``paretoFront_gen<G>.log`` every few
generations.

It is not an independent check: it shares the spec's reading with the code it tests, and it
evaluates with evoplat's own Arrowbot evaluator. The ground truth is the original server's logs
in ``../shared/original-runs`` (tests/reproduce/test_original_runs.py replays them). This
stand-in is kept only for what those logs do not cover: stochastic fronts (P_CC < 1, the n(n-1)
draws per front and the empty-front retry), sparse starts, jump mutation, morphology mutation
with P_mm > 0 and N != 3. Its evaluator is the one the original logs pin down bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evoplat.families import load_family
from evoplat_workers.arrowbot import ArrowbotGenome

FAMILY = load_family("arrowbot")


@dataclass
class Indiv:
    id: int
    m: list[int]
    w: list[int]
    score: float = 0.0


def afpr(x: float) -> str:
    return ("%0.10f" % x) if x < 0 else ("%0.11f" % x)


def emulate(
    folder: Path,
    *,
    seed: int,
    n: int = 3,
    population: int = 20,
    generations: int = 60,
    p_mm: float = 0.2,
    p_cc: float = 1.0,
    move: bool = True,
    sparse: bool = False,
    front_period: int = 5,
) -> tuple[Path, Path]:
    """Run the emulated server; returns (log path, ini path)."""
    rs = np.random.RandomState(seed)
    counter = [0]

    def new_id() -> int:
        counter[0] += 1
        return counter[0] - 1

    length = 2 * n * n
    params = FAMILY.resolve({"segments": n})

    def evaluate(indivs: list[Indiv]) -> None:
        genomes = [ArrowbotGenome(tuple(i.m), tuple(i.w)) for i in indivs]
        for indiv, error in zip(
            indivs, FAMILY.evaluate_batch(genomes, params)["error"], strict=True
        ):
            indiv.score = float("%.10e" % (-float(error)))

    def r(k: int) -> int:
        return int(rs.randint(0, k))

    def mutate_controller(w: list[int]) -> None:
        rs.random_sample()  # tested against a mutation probability of 1.0
        while True:
            u = rs.random_sample()
            zeros = [j for j, v in enumerate(w) if v == 0]
            nonzero = [j for j, v in enumerate(w) if v != 0]
            if u < 0.09999999999999998:
                if zeros:
                    position = zeros[r(len(zeros))]  # the position first, then the sign (§3)
                    w[position] = [-1, 1][r(2)]
                    break
            elif u < 0.19999999999999996:
                if nonzero:
                    w[nonzero[r(len(nonzero))]] = 0
                    break
            elif zeros:
                w[zeros[r(len(zeros))]] = 1
                break
        new_id()

    def mutate(child: Indiv) -> None:
        roll = rs.random_sample()
        if 0 < roll <= p_mm:
            if move:
                while True:
                    pos = r(n)
                    inc = [-1, 0, 1][r(3)]
                    old = child.m[pos]
                    child.m[pos] = min(max(old + inc, 0), n)
                    if child.m[pos] != old:
                        break
            else:
                child.m = [r(n + 1) for _ in range(n)]
            new_id()
        else:
            mutate_controller(child.w)
        child.id = new_id()

    def dominated(a: Indiv, b: Indiv, cost_a: int, cost_b: int) -> bool:
        fa, fb = -a.score, -b.score
        if fa == fb:
            return a.id < b.id if cost_a == cost_b else cost_a > cost_b
        return fa > fb and cost_a >= cost_b

    def front_of(pop: list[Indiv], ignore_cost: bool = False) -> list[Indiv]:
        cost = {id(i): 0 if ignore_cost else sum(1 for v in i.w if v) for i in pop}
        out = []
        for a in pop:
            beaten = False
            for b in pop:
                if a is b:
                    continue
                if p_cc == 1.0:
                    if dominated(a, b, cost[id(a)], cost[id(b)]):
                        beaten = True
                    continue
                u = rs.random_sample()
                if u > p_cc:
                    if -a.score > -b.score or (-a.score == -b.score and a.id < b.id):
                        beaten = True
                elif dominated(a, b, cost[id(a)], cost[id(b)]):
                    beaten = True
            if not beaten:
                out.append(a)
        if not out and p_cc != 1.0:
            return front_of(pop, ignore_cost=True)
        return out

    pop = []
    for _ in range(population):
        own = new_id()
        new_id()
        m = [r(n + 1) for _ in range(n)]
        new_id()
        w = [r(3) - 1 for _ in range(length)]
        if sparse:
            new_id()
            w = [0] * length
            mutate_controller(w)
        pop.append(Indiv(own, m, w))
    evaluate(pop)
    pop.sort(key=lambda i: i.score)
    front = front_of(pop)
    lines = []

    def log(g: int) -> None:
        best = pop[-1]
        lines.append(f"{g} {afpr(best.score)} {best.id} " + " ".join(map(str, best.m + best.w)))
        if front_period and g % front_period == 0:
            (folder / f"paretoFront_gen{g}.log").write_text(
                "# Columns: score ID indivDesc0 indivDesc1 ...\n"
                + "".join(
                    f"{afpr(i.score)} {i.id} " + " ".join(map(str, i.m + i.w)) + "\n" for i in front
                )
            )

    log(0)
    for g in range(1, generations + 1):
        children = []
        while len(children) + len(front) < population:
            parent = front[r(len(front))]
            child = Indiv(parent.id, list(parent.m), list(parent.w))
            mutate(child)
            children.append(child)
        evaluate(children)
        pop = children + front
        pop.sort(key=lambda i: i.score)
        front = front_of(pop)
        log(g)

    evol = {
        "genStopAfter": generations,
        "initialPopulationType": "sparse" if sparse else "random",
        "populationSize": population,
        "randomSeed": seed,
        "secondObjectiveProbability": p_cc,
    }
    morph = "integerVectorSymmetricRangeMutations" if move else "integerVectorRandomJumps"
    indiv = {
        "compositeClass0": morph,
        "compositeClass1": "trinaryWeights",
        "initLowerLimitClass0": 0,
        "initUpperLimitClass0": n,
        "lengthClass0": n,
        "lengthClass1": length,
        "mutExplorationClass1": 0.8,
        "mutInsDelRatioClass1": 1,
        "mutationAmplitudeClass0": 1,
        "probabilityOfMutatingClass0": p_mm,
    }

    def header(d: dict[str, object]) -> str:
        return "{" + ",".join(f"'{k}': {d[k]}" for k in sorted(d)) + "}"

    log_path = folder / f"bestIndividual{seed}.log"
    log_path.write_text(
        f"# Evolver parameters: {header(evol)}\n# Individual parameters: {header(indiv)}\n"
        "# Columns: generation score ID indivDesc0 indivDesc1 ...\n" + "\n".join(lines) + "\n"
    )
    ini_path = folder / "evs.ini"
    ini_path.write_text(
        "[classes]\nindividual = compositeFixedProbabilities\ncommunicator = chunkedUnixPipe\n"
        "evolver = cluneSimplifiedMorphologyControlIndividuals\n\n[indivParams]\n"
        + "".join(f"{k} = {v}\n" for k, v in indiv.items())
        + "\n[evolParams]\n"
        + "".join(f"{k} = {v}\n" for k, v in evol.items() if k != "randomSeed")
        + "logBestIndividual = yes ; comments after values are allowed\n"
    )
    return log_path, ini_path
