"""Modularity Q of a network by Louvain community detection (Blondel et al. 2008).

The graph is the undirected simple graph whose edges are the nonzero weights (i-j and j-i
merged, signs ignored). A self-loop counts once towards its node's degree, as in the original
program (Blondel's implementation, which the 2015 analysis used); networkx counts it twice.
Louvain visits nodes in a random order; the order is seeded from the genome's own bytes, so a
network always gets the same Q, in any run and any process. Small networks (N <= 64) use
bitsets for the first level, where nearly all the work is.
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Sequence


def seed_of(data: bytes) -> int:
    """The Louvain seed of a genome: a hash of N (one byte) and its weights as signed bytes,
    which does not depend on how genomes are stored."""
    return int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "big")


def modularity(values: Sequence[int], n: int, seed: int) -> float:
    """Q of the best partition Louvain finds (0 for a network without connections)."""
    q = louvain(values, n, seed)[0]
    # One community of everything is exactly 0; summing its terms leaves a rounding residue.
    return 0.0 if abs(q) < 1e-12 else q


def louvain(values: Sequence[int], n: int, seed: int) -> tuple[float, list[int]]:
    """(Q, community of each node) of the best partition found."""
    adj = [0] * n
    loop = [0] * n
    for r in range(n):
        row = r * n
        for c in range(n):
            if values[row + c]:
                if r == c:
                    loop[r] = 1
                else:
                    adj[r] |= 1 << c
                    adj[c] |= 1 << r
    degree = [adj[i].bit_count() + loop[i] for i in range(n)]
    m2 = sum(degree)
    if m2 == 0:
        return 0.0, list(range(n))
    rng = random.Random(seed)
    community = _first_level(adj, degree, m2, rng)
    # Later levels work on the (small) graph of communities, with weights.
    weights: list[dict[int, int]] = []
    labels: dict[int, int] = {}
    node_label = [labels.setdefault(c, len(labels)) for c in community]
    weights = [{} for _ in labels]
    for i in range(n):
        a = node_label[i]
        if loop[i]:
            weights[a][a] = weights[a].get(a, 0) + 1
        bits = adj[i]
        while bits:
            low = bits & -bits
            j = low.bit_length() - 1
            bits ^= low
            b = node_label[j]
            weights[a][b] = weights[a].get(b, 0) + 1
    membership = node_label
    while True:
        moved, parts = _weighted_level(weights, m2, rng)
        if not moved:
            break
        relabel: dict[int, int] = {}
        part_label = [relabel.setdefault(p, len(relabel)) for p in parts]
        membership = [part_label[m] for m in membership]
        merged: list[dict[int, int]] = [{} for _ in relabel]
        for source, links in enumerate(weights):
            for other, count in links.items():
                pa, pb = part_label[source], part_label[other]
                merged[pa][pb] = merged[pa].get(pb, 0) + count
        weights = merged
    return _q(weights, m2), membership


def _first_level(adj: list[int], degree: list[int], m2: int, rng: random.Random) -> list[int]:
    n = len(adj)
    community = list(range(n))
    members = [1 << i for i in range(n)]
    total = degree[:]
    order = list(range(n))
    rng.shuffle(order)
    moved = True
    while moved:
        moved = False
        for i in order:
            bit = 1 << i
            own = community[i]
            members[own] &= ~bit
            total[own] -= degree[i]
            k = degree[i]
            best, best_gain = own, (adj[i] & members[own]).bit_count() - total[own] * k / m2
            seen = {own}
            bits = adj[i]
            while bits:
                low = bits & -bits
                bits ^= low
                c = community[low.bit_length() - 1]
                if c in seen:
                    continue
                seen.add(c)
                gain = (adj[i] & members[c]).bit_count() - total[c] * k / m2
                if gain > best_gain:
                    best, best_gain = c, gain
            members[best] |= bit
            total[best] += degree[i]
            if best != own:
                community[i] = best
                moved = True
    return community


def _weighted_level(
    weights: list[dict[int, int]], m2: int, rng: random.Random
) -> tuple[bool, list[int]]:
    n = len(weights)
    degree = [sum(row.values()) for row in weights]
    community = list(range(n))
    total = degree[:]
    order = list(range(n))
    rng.shuffle(order)
    any_move = False
    moved = True
    while moved:
        moved = False
        for i in order:
            own = community[i]
            total[own] -= degree[i]
            links: dict[int, int] = {}
            for j, w in weights[i].items():
                if j != i:
                    links[community[j]] = links.get(community[j], 0) + w
            k = degree[i]
            best, best_gain = own, links.get(own, 0) - total[own] * k / m2
            for c, w in links.items():
                gain = w - total[c] * k / m2
                if gain > best_gain:
                    best, best_gain = c, gain
            total[best] += degree[i]
            if best != own:
                community[i] = best
                moved = any_move = True
    return any_move, community


def _q(weights: list[dict[int, int]], m2: int) -> float:
    q = 0.0
    for a, row in enumerate(weights):
        inside = row.get(a, 0)
        tot = sum(row.values())
        q += inside / m2 - (tot / m2) ** 2
    return q
