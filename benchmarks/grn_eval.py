"""Genomes per second of the batched GRN evaluator against a per-genome numpy evaluator.

The baseline is the original's way: for each genome and each of its N perturbed starts, one
numpy matrix-vector product and sign per step, stopping at a fixed point (20 steps at most).
The genomes are a realistic mix: every genome of short P&CC runs from random and from sparse
initial populations (dense early networks, sparse later ones). Fitness only (Q is a separate
computation; its cost is printed too).

Run: .venv/bin/python benchmarks/grn_eval.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from evoplat.algorithms import StochasticPareto
from evoplat.families import evaluate, load_family

FAMILY = load_family("grn")


def run_genomes(n: int, initial: str, generations: int) -> list:
    fparams = FAMILY.resolve({"size": n, "initial": initial, "modularity": "best"})
    aparams = StochasticPareto.resolve(
        {"population": 100, "p_cc": 0.25, "tie_break": "none"}, FAMILY
    )
    algo = StochasticPareto.create(FAMILY, fparams, aparams, seed=5, rng="default")
    seen = []
    for _ in range(generations + 1):
        asked = algo.ask()
        seen.extend(i.genome for i in asked)
        algo.tell(evaluate(FAMILY, [i.genome for i in asked], fparams))
    return seen


def baseline_fitness(genome, n: int) -> float:
    a = np.array(genome.values, dtype=np.int64).reshape(n, n)
    goal = np.array([1 - 2 * (i % 2) for i in range(1, n + 1)])
    score = 0.0
    for k in range(n):
        s = goal.copy()
        s[k] = -s[k]
        for _ in range(20):
            nxt = np.where(a @ s > 0, 1, -1)
            if (nxt == s).all():
                score += (1 - int((s != goal).sum()) / n) ** 5
                break
            s = nxt
    score /= n
    return -math.expm1(-3 * score)


def best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    gens = 10 if args.quick else 60
    print(f"{'N':>3} {'genomes':>8} {'baseline/s':>11} {'batched/s':>10} {'ratio':>7} {'Q/s':>8}")
    for n in (10, 30):
        genomes = run_genomes(n, "random", gens) + run_genomes(n, "sparse", gens)
        step = max(1, len(genomes) // 2000)
        sample = genomes[::step][:2000]
        base = sample[:: max(1, len(sample) // 300)]
        params = FAMILY.resolve({"size": n, "modularity": "best"})
        got = FAMILY.evaluate_batch(base, params)["fitness"]
        assert all(baseline_fitness(g, n) == f for g, f in zip(base, got, strict=True))
        # Best of several: this machine's timings vary by 10-30% from one call to the next.
        t_base = best_of(3, lambda b=base: [baseline_fitness(g, n) for g in b]) / len(base)
        t_batch = best_of(7, lambda s=sample: FAMILY.evaluate_batch(s, params)) / len(sample)
        t_q = best_of(1, lambda s=sample[:300]: [FAMILY.q(g) for g in s]) / 300
        print(
            f"{n:>3} {len(genomes):>8} {1 / t_base:>11,.0f} {1 / t_batch:>10,.0f} "
            f"{t_base / t_batch:>6.0f}x {1 / t_q:>8,.0f}"
        )
    print(
        "batched: 2000 genomes per call (a segment task's lockstep batch); target >= 50x at N = 30"
    )


if __name__ == "__main__":
    main()
