"""GRN fitness against hand-computed values and an independent slow implementation; Q."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from evoplat.algorithms import DefaultStream
from evoplat.families import load_family
from evoplat_workers.grn import GrnGenome
from evoplat_workers.grn._modularity import louvain

FAMILY = load_family("grn")
MAX_FITNESS = 1 - math.exp(-3)


def params(**kw: object) -> dict[str, object]:
    return FAMILY.resolve(kw)


def target(n: int) -> list[int]:
    return [1 - 2 * (i % 2) for i in range(1, n + 1)]


def slow_fitness(values: list[int], n: int, *, zero: int = -1, steps: int = 20) -> float:
    """grn.md, written out with plain Python lists."""
    a = [values[r * n : (r + 1) * n] for r in range(n)]
    goal = target(n)
    score = 0.0
    for k in range(n):
        s = list(goal)
        s[k] = -s[k]
        for _ in range(steps):
            nxt = []
            for r in range(n):
                x = sum(a[r][c] * s[c] for c in range(n))
                nxt.append(1 if x > 0 else (zero if x == 0 else -1))
            if nxt == s:
                h = sum(1 for i in range(n) if s[i] != goal[i])
                score += (1 - h / n) ** 5
                break
            s = nxt
    score /= n
    return -math.expm1(-3 * score)


def evaluate(values: list[int], n: int, **kw: object) -> dict[str, float]:
    out = FAMILY.evaluate_batch([GrnGenome.of(tuple(values))], params(size=n, **kw))
    return {k: float(v[0]) for k, v in out.items()}


@pytest.mark.parametrize("n", [4, 10, 30])
def test_known_networks(n: int) -> None:
    empty = [0] * (n * n)
    ones = sum(1 for g in target(n) if g > 0)  # sigma(0) = -1 sends everything to -1
    expected_empty = -math.expm1(-3 * ((1 - ones / n) ** 5 * n / n))
    assert evaluate(empty, n)["fitness"] == pytest.approx(expected_empty, rel=1e-15)
    identity = [1 if r == c else 0 for r in range(n) for c in range(n)]
    # Every perturbed start is already a fixed point, one gene away from the target.
    assert evaluate(identity, n)["fitness"] == pytest.approx(-math.expm1(-3 * (1 - 1 / n) ** 5))
    minus_identity = [-v for v in identity]
    assert evaluate(minus_identity, n)["fitness"] == 0.0  # s -> -s: a cycle, never a fixed point
    s = target(n)
    hopfield = [s[r] * s[c] for r in range(n) for c in range(n)]
    assert evaluate(hopfield, n)["fitness"] == pytest.approx(MAX_FITNESS)
    assert f"{evaluate(hopfield, n)['fitness']:.12f}" == "0.950212931632"


def test_single_connection_networks_equal_the_slow_version() -> None:
    n = 6
    for slot in range(n * n):
        for sign in (-1, 1):
            values = [0] * (n * n)
            values[slot] = sign
            assert evaluate(values, n)["fitness"] == slow_fitness(values, n)


@pytest.mark.parametrize("n", [5, 10, 30])
def test_random_networks_equal_the_slow_version_bit_for_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    genomes = []
    for density in (0.05, 0.2, 0.6, 1.0):
        for _ in range(25):
            m = rng.integers(-1, 2, n * n) * (rng.random(n * n) < density)
            genomes.append(GrnGenome.of(tuple(int(v) for v in m)))
    got = FAMILY.evaluate_batch(genomes, params(size=n))["fitness"]
    for g, f in zip(genomes, got, strict=True):
        assert f == slow_fitness(list(g.values), n)
    text = FAMILY.evaluate_batch(genomes[:40], params(size=n, sign_of_zero="positive"))
    for g, f in zip(genomes[:40], text["fitness"], strict=True):
        assert f == slow_fitness(list(g.values), n, zero=1)


def test_sign_of_zero_under_both_variants() -> None:
    # N = 3, target (-1, 1, -1): the empty network goes to all -1 [code] (one gene off) or to
    # all +1 [text] (two genes off).
    empty = [0] * 9
    assert evaluate(empty, 3)["fitness"] == pytest.approx(-math.expm1(-3 * (1 - 1 / 3) ** 5))
    assert evaluate(empty, 3, sign_of_zero="positive")["fitness"] == pytest.approx(
        -math.expm1(-3 * (1 - 2 / 3) ** 5)
    )


def test_connections_density_and_a_result_independent_of_the_batch() -> None:
    stream = DefaultStream.seeded(4)
    p = params(size=10)
    genomes = [FAMILY.initial(stream, p)[0] for _ in range(40)]
    together = FAMILY.evaluate_batch(genomes, p)
    for i, g in enumerate(genomes):
        alone = FAMILY.evaluate_batch([g], p)
        for name in ("fitness", "connections", "density", "q"):
            assert alone[name][0] == together[name][i]
        assert together["connections"][i] == g.connections
        assert together["density"][i] == g.connections / 100


def test_two_targets_average() -> None:
    s = target(4)
    hopfield = [s[r] * s[c] for r in range(4) for c in range(4)]
    # s s^T has both s and -s as attractors.
    assert evaluate(hopfield, 4, targets="alternating-both")["fitness"] == pytest.approx(
        MAX_FITNESS
    )


def cliques(sizes: list[int], bridges: list[tuple[int, int]] = ()) -> tuple[list[int], int]:  # type: ignore[assignment]
    n = sum(sizes)
    values = [0] * (n * n)
    start = 0
    for size in sizes:
        for i in range(start, start + size):
            for j in range(start, start + size):
                if i < j:
                    values[i * n + j] = 1
        start += size
    for i, j in bridges:
        values[i * n + j] = -1
    return values, n


def test_q_of_graphs_with_known_communities() -> None:
    values, n = cliques([5, 5, 5, 5])
    assert louvain(values, n, 0)[0] == pytest.approx(1 - 1 / 4)  # k disjoint cliques: 1 - 1/k
    values, n = cliques([5, 5], [(4, 5)])
    q, parts = louvain(values, n, 1)
    assert parts[:5] == [parts[0]] * 5 and parts[5:] == [parts[5]] * 5 and parts[0] != parts[5]
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from((i, j) for i in range(n) for j in range(n) if values[i * n + j])
    assert q == pytest.approx(nx.community.modularity(graph, [set(range(5)), set(range(5, 10))]))
    assert louvain([0] * 16, 4, 0)[0] == 0.0
    complete = [1] * 16
    assert louvain([v if i % 5 else 0 for i, v in enumerate(complete)], 4, 0)[0] == (
        pytest.approx(0.0)
    )


def test_q_is_reproducible_and_counts_a_self_loop_once() -> None:
    values, n = cliques([4, 4], [(0, 4)])
    a = FAMILY.q(GrnGenome.of(tuple(values)))
    assert a == FAMILY.q(GrnGenome.of(tuple(values)))
    looped = list(values)
    looped[0] = 1  # a self-loop on gene 0
    q_loop, parts = louvain(looped, n, 0)
    # Blondel's convention: the loop adds 1 to gene 0's degree and 1 inside its community.
    m2 = (
        sum(
            1
            for i in range(n)
            for j in range(n)
            if i != j and (values[i * n + j] or values[j * n + i])
        )
        + 1
    )
    groups: dict[int, list[int]] = {}
    for node, c in enumerate(parts):
        groups.setdefault(c, []).append(node)

    def degree(i: int) -> int:
        return sum(1 for j in range(n) if j != i and (looped[i * n + j] or looped[j * n + i])) + (
            1 if looped[i * n + i] else 0
        )

    expected = 0.0
    for members in groups.values():
        inside = sum(
            1
            for i in members
            for j in members
            if i != j and (looped[i * n + j] or looped[j * n + i])
        )
        inside += sum(1 for i in members if looped[i * n + i])
        expected += inside / m2 - (sum(degree(i) for i in members) / m2) ** 2
    assert q_loop == pytest.approx(expected)


def test_best_mode_leaves_q_to_the_summary() -> None:
    s = target(6)
    hopfield = GrnGenome.of(tuple(s[r] * s[c] for r in range(6) for c in range(6)))
    p = params(size=6, modularity="best")
    assert math.isnan(FAMILY.evaluate_batch([hopfield], p)["q"][0])
    assert FAMILY.summarize([hopfield], p, best=hopfield) == {"best_q": FAMILY.q(hopfield)}
