"""Genomes per second of the batched Arrowbot evaluator against a per-genome numpy RK4.

The baseline is what one would write first: for each genome and each of its N target runs,
classic RK4 with one numpy matrix-vector product per right-hand-side call (and the same
divergence guard). The genomes are the ones a real run evaluates: every child of a 300-generation
stochastic Pareto run (plus its initial population), so stable and unstable controllers mix as
they do in practice.

Run: .venv/bin/python benchmarks/arrowbot_eval.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from evoplat.algorithms import StochasticPareto
from evoplat.families import evaluate, load_family

FAMILY = load_family("arrowbot")


def run_genomes(n: int, generations: int, population: int) -> list:
    """Every genome a short real run evaluates, in order."""
    fparams = FAMILY.resolve({"segments": n})
    aparams = StochasticPareto.resolve({"population": population}, FAMILY)
    algo = StochasticPareto.create(FAMILY, fparams, aparams, seed=2024, rng="default")
    seen = []
    for _ in range(generations + 1):
        asked = algo.ask()
        genomes = [i.genome for i in asked]
        seen.extend(genomes)
        algo.tell(evaluate(FAMILY, genomes, fparams))
    return seen


def baseline_error(genome, n: int, dt: float = 0.1, steps: int = 100) -> float:
    """Per genome, per target: textbook RK4 with numpy matrix-vector products."""
    m = np.array(genome.morphology)
    c = np.array(genome.controller, dtype=float)
    w = c[: n * n].reshape(n, n)
    y = c[n * n :].reshape(n, n)
    j = np.zeros((n, n))
    for i, mi in enumerate(m):
        if mi:
            j[i, mi - 1] = 1.0
    k = np.tril(np.ones((n, n)))
    phi = y - w @ j @ k
    logs = []
    for t in range(n):
        target = np.zeros(n)
        target[t] = 1.0
        psi = w @ target
        x = np.zeros(n)
        calls = 0
        frozen = False

        def f(s: np.ndarray) -> np.ndarray:
            nonlocal calls, frozen
            calls += 1
            if calls % 40 == 0 and np.max(np.abs(s)) >= 100:
                frozen = True
            return np.zeros(n) if frozen else psi + phi @ s

        for _ in range(steps):
            k1 = f(x)
            k2 = f(x + dt / 2 * k1)
            k3 = f(x + dt / 2 * k2)
            k4 = f(x + dt * k3)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        e = float(np.sum((target - k @ x) ** 2))
        logs.append(math.log10(e) if e > 0 else -math.inf)
    return sum(logs) / n


def best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer genomes, one repeat")
    args = parser.parse_args()
    repeats = 1 if args.quick else 3
    print(
        f"{'N':>3} {'genomes':>8} {'baseline/s':>11} {'batch 1 gen/s':>14} "
        f"{'ratio':>7} {'batch 2000/s':>13} {'ratio':>7}"
    )
    for n, population in ((3, 50), (5, 100), (10, 200)):
        genomes = run_genomes(n, 20 if args.quick else 300, population)
        params = FAMILY.resolve({"segments": n})
        # One sample spread over the whole run, used by all three measurements.
        step = max(1, len(genomes) // 2000)
        sample = (genomes[::step] * 2)[:2000]
        base = sample[:: max(1, len(sample) // (60 if args.quick else 300))]
        check = FAMILY.evaluate_batch(base, params)["error"]
        # The textbook RK4 order changes the last bits (the spec: the rounded score of about
        # 1% of random genomes); the two must agree otherwise.
        agree = sum(
            math.isclose(baseline_error(g, n), e, rel_tol=1e-9, abs_tol=1e-9)
            for g, e in zip(base, check, strict=True)
        )
        assert agree >= 0.97 * len(base), f"N={n}: only {agree} of {len(base)} agree"
        t_base = best_of(1, lambda b=base: [baseline_error(g, n) for g in b]) / len(base)
        size = population - population // 8  # a generation's children, about

        def per_generation(s=sample, k=size) -> None:
            for i in range(0, len(s), k):
                FAMILY.evaluate_batch(s[i : i + k], params)

        t_gen = best_of(repeats, per_generation) / len(sample)
        t_big = best_of(repeats, lambda s=sample: FAMILY.evaluate_batch(s, params)) / len(sample)
        print(
            f"{n:>3} {len(genomes):>8} {1 / t_base:>11,.0f} {1 / t_gen:>14,.0f} "
            f"{t_base / t_gen:>6.0f}x {1 / t_big:>13,.0f} {t_base / t_big:>6.0f}x"
        )
    print(
        "batch 1 gen: one generation's children of one run; batch 2000: runs evaluated in "
        "lockstep (what segment tasks do)."
    )


if __name__ == "__main__":
    main()
