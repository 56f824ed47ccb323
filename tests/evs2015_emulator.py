"""A stand-in for the 2015 evolution server (GRN runs), written from grn-replay.md alone.

Every draw and id of the spec, in order, with numpy's legacy RandomState in plain Python
loops; the fitness is computed here too, with plain lists. It writes the server's files: a
``config.ini``, ``bestIndividual<seed>.log`` (``generation score id weights...`` for
generations 0..G, the score as Python 2 printed it: 12 significant digits) and, every
``population_period`` generations, ``population_gen<G>.log`` (the whole sorted population).

It is not an independent check: it shares the spec's reading with the code it tests. The ground
truth is the original server's log in ``../shared/original-runs/grn`` (a P&CC run, random start,
N = 10; tests/reproduce/test_original_runs.py replays it). This stand-in is kept for what that
log does not cover: P&TSM, sparse starts, other N and insert/delete ratios, logged populations
and the 2015 numpy's 12-digit scores.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Net:
    id: int
    v: list[int]
    score: float = 0.0
    age: int = 0


def py2(x: float) -> str:
    text = "%.12g" % x  # Python 2's str(float), which also wrote 0.0 rather than 0
    return text + ".0" if text.lstrip("-").isdigit() else text


def fitness(v: list[int], n: int) -> float:
    goal = [1 - 2 * (i % 2) for i in range(1, n + 1)]
    score = 0.0
    for k in range(n):
        s = list(goal)
        s[k] = -s[k]
        for _ in range(20):
            nxt = [1 if sum(v[r * n + c] * s[c] for c in range(n)) > 0 else -1 for r in range(n)]
            if nxt == s:
                score += (1 - sum(1 for i in range(n) if s[i] != goal[i]) / n) ** 5
                break
            s = nxt
    score /= n
    return -math.expm1(-3 * score)


def emulate(
    folder: Path,
    *,
    seed: int,
    n: int = 6,
    population: int = 20,
    generations: int = 30,
    algorithm: str = "pcc",  # pcc, or ptsm
    sparse: bool = True,
    p: float = 0.25,
    ratio: float = 1.0,
    score_12g: bool = False,
    population_period: int = 5,
) -> tuple[Path, Path]:
    rs = np.random.RandomState(seed)
    counter = [0]

    def new_id() -> int:
        counter[0] += 1
        return counter[0] - 1

    def r(k: int) -> int:
        return int(rs.randint(0, k))

    d_f = (1 - 0.5) / (ratio + 1)
    i_f = 1 - 0.5 - d_f
    d_i = d_f + i_f

    def mutate_node(v: list[int], node: int) -> None:
        col = [k * n + node for k in range(n)]
        reg = sum(1 for s in col if v[s])

        def delete() -> None:
            pos = r(reg)
            v[[s for s in col if v[s]][pos]] = 0

        def insert(regs: int) -> None:
            pos = r(n - regs)
            slot = [s for s in col if not v[s]][pos]
            v[slot] = -1 if rs.random_sample() < 0.5 else 1

        u = rs.random_sample()
        if u < d_f and reg != 0:
            delete()
        elif u < d_i and reg != n:
            insert(reg)
        else:
            if reg != 0:
                delete()
                reg -= 1
            insert(reg)

    def mutate(v: list[int]) -> int:
        for node in range(n):
            if rs.random_sample() < 0.05:
                mutate_node(v, node)
        return new_id()

    def evaluate(nets: list[Net]) -> None:
        for net in nets:
            f = fitness(net.v, n)
            net.score = float(py2(f)) if score_12g else f

    def dom2(a: Net, b: Net, fa: float, fb: float) -> bool:
        if -a.score == -b.score:
            return a.id < b.id if fa == fb else fa > fb
        return -a.score > -b.score and fa >= fb

    def front_of(pop: list[Net]) -> list[Net]:
        out = []
        for a in pop:
            beaten = False
            for b in pop:
                if a is b:
                    continue
                if algorithm == "ptsm":
                    if dom2(a, b, a.age, b.age):
                        beaten = True
                    continue
                u = rs.random_sample()
                cost_a = sum(1 for x in a.v if x)
                cost_b = sum(1 for x in b.v if x)
                if u > p:
                    if a.score < b.score:
                        beaten = True
                elif dom2(a, b, cost_a, cost_b):
                    beaten = True
            if not beaten:
                out.append(a)
        return out

    pop = []
    for _ in range(population):
        own = new_id()
        v = [r(3) - 1 for _ in range(n * n)]
        if sparse:
            new_id()
            v = [0] * (n * n)
            own = mutate(v)
        pop.append(Net(own, v))
    evaluate(pop)
    pop.sort(key=lambda x: x.score)
    # Generation 0 is logged too (the original log in ../shared/original-runs/grn has it).
    best = pop[-1]
    lines = [f"0 {py2(best.score)} {best.id} " + " ".join(map(str, best.v))]
    for g in range(1, generations + 1):
        front = front_of(pop)
        new = list(front)
        while len(new) < population:
            parent = front[r(len(front))]
            child = Net(parent.id, list(parent.v))
            child.id = mutate(child.v)
            child.age = 0
            new.append(child)
        evaluate(new)
        new.sort(key=lambda x: x.score)
        if algorithm == "ptsm":
            for net in new:
                net.age += 1
        pop = new
        best = pop[-1]
        lines.append(f"{g} {py2(best.score)} {best.id} " + " ".join(map(str, best.v)))
        if population_period and g % population_period == 0:
            (folder / f"population_gen{g}.log").write_text(
                "# Columns: score ID indivDesc0 indivDesc1 ...\n"
                + "".join(f"{py2(x.score)} {x.id} " + " ".join(map(str, x.v)) + "\n" for x in pop)
            )
    log = folder / f"bestIndividual{seed}.log"
    log.write_text(
        "# Columns: generation score ID indivDesc0 indivDesc1 ...\n" + "\n".join(lines) + "\n"
    )
    evolver = {"pcc": "cluneSimplifiedStochastic", "ptsm": "afpo2"}[algorithm]
    ini = folder / "config.ini"
    ini.write_text(
        f"[classes]\nindividual = triVecAdvMutESWLike\ncommunicator = unixPipe\n"
        f"evolver = {evolver}\n\n[indivParams]\nlength = {n * n}\nmutProbability = 0.05\n"
        f"mutExploration = 0.5\nmutInsDelRatio = {ratio}\n\n[evolParams]\n"
        f"populationSize = {population}\ngenStopAfter = {generations}\n"
        f"initialPopulationType = {'sparse' if sparse else 'random'}\n"
        + (f"secondObjectiveProbability = {p}\n" if algorithm == "pcc" else "")
    )
    return log, ini
