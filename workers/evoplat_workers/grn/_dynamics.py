"""Batched GRN fitness (spec: grn.md "Dynamics and fitness", grn-replay.md "Scores").

All genomes and all N perturbed starts of each are iterated together: the states are one
(genomes, genes, starts) array of booleans (True = +1) and each step is one stacked matrix
product. With s = 2b - 1, ``A s > 0`` is ``A b > r / 2`` for the row sums r, all exact small
numbers in float32, so no rounding is involved anywhere in the dynamics. A start stops at the
first step that leaves its state unchanged (a fixed point); a genome leaves the working set
once all its starts have reached fixed points. The score then follows the original's floating-point
order: a sequential sum over the starts of C ``pow(1 - H/N, 5)``, divided by N, and
``-expm1(-3 * score)``.
"""

from __future__ import annotations

import math

import numpy as np


def target_patterns(kind: str, n: int) -> list[np.ndarray]:
    """The target attractors: s'_i = 1 - 2 (i mod 2) for i = 1..N, and its negation too for
    ``alternating-both``."""
    first = np.array([1 - 2 * (i % 2) for i in range(1, n + 1)], dtype=np.int8)
    return [first] if kind == "alternating" else [first, -first]


def attractor_distances(
    matrices: np.ndarray, target: np.ndarray, *, steps: int, zero_is_positive: bool
) -> np.ndarray:
    """Hamming distance to ``target`` of the fixed point each perturbed start reaches, or -1.

    A start converges if some update leaves its state unchanged within ``steps`` updates; a
    fixed point stays fixed, so that is the case exactly when the last two states are equal,
    and it suffices to compare states now and then: a genome whose starts are all fixed at a
    check leaves the working set, the others run to the last step.

    Args:
        matrices: (genomes, N, N) weights in {-1, 0, 1}.
        target: (N,) the attractor, entries +-1; start k is it with gene k flipped.
        steps: at most this many updates per start.
        zero_is_positive: sigma(0) = +1 ([text]) instead of -1 ([code]).

    Returns:
        (genomes, N) distances, -1 where the start did not converge.
    """
    count, n, _ = matrices.shape
    goal = target > 0
    start = np.repeat(goal[:, None], n, axis=1)
    start[np.arange(n), np.arange(n)] ^= True  # column k: the target with gene k flipped
    state = np.broadcast_to(start, (count, n, n)).copy()  # (genome, gene, start)
    weights = matrices.astype(np.float32)
    half = weights.sum(axis=2, keepdims=True) / np.float32(2)
    distances = np.full((count, n), -1, dtype=np.int64)
    rows = np.arange(count)
    for step in range(1, steps + 1):
        product = weights @ state.astype(np.float32)
        following = product >= half if zero_is_positive else product > half
        if step == steps or step in _CHECKS:
            fixed = ~(following ^ state).any(axis=1)
            done = fixed.all(axis=1) if step < steps else np.ones(len(rows), dtype=bool)
            if done.any():
                genome, which = np.nonzero(fixed & done[:, None])
                distances[rows[genome], which] = (following[genome, :, which] != goal).sum(axis=1)
                keep = ~done
                if not keep.any():
                    break
                weights, half, following, rows = (
                    weights[keep],
                    half[keep],
                    following[keep],
                    rows[keep],
                )
        state = following
    return distances


_CHECKS = frozenset((2, 4, 7))
"""Steps after which finished genomes leave the working set. Most genomes that converge do so
within a few steps, and a check costs about as much as a step, so there are few of them
(benchmarks/grn_eval.py: 2, 4, 7 ran about 1.5x faster than checking at nine steps)."""


def fitness_of_distances(distances: np.ndarray, n: int) -> np.ndarray:
    """Fitness per genome from its starts' distances, in the original's order of operations."""
    table = np.array([(1.0 - h / n) ** 5 for h in range(n + 1)] + [0.0])  # -1 -> 0.0
    contributions = table[np.where(distances >= 0, distances, n + 1)]
    score = np.zeros(distances.shape[0])
    for k in range(n):
        score = score + contributions[:, k]
    score = score / n
    return np.array([-math.expm1(-3.0 * s) for s in score.tolist()])


def fitness(
    matrices: np.ndarray, *, targets: str, steps: int, zero_is_positive: bool
) -> np.ndarray:
    """Fitness per genome: the mean over the target attractors."""
    n = matrices.shape[1]
    per_target = [
        fitness_of_distances(
            attractor_distances(matrices, t, steps=steps, zero_is_positive=zero_is_positive), n
        )
        for t in target_patterns(targets, n)
    ]
    if len(per_target) == 1:
        return per_target[0]
    total = per_target[0].copy()
    for f in per_target[1:]:
        total = total + f
    return total / len(per_target)
