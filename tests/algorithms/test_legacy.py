"""evs-legacy mode: the original server's MT19937 primitives, ids and draw sequence."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evoplat.algorithms import LegacyStream, StochasticPareto, make_stream, restore_stream
from evoplat.families import evaluate, load_family
from evoplat_workers.arrowbot import ArrowbotGenome

from legacy_words import Words

ARROWBOT = load_family("arrowbot")


@pytest.mark.parametrize("seed", [0, 1, 46900213, 2**32 - 1])
def test_primitives_equal_the_spec_on_raw_words(seed: int) -> None:
    words = Words(seed)
    stream = LegacyStream.seeded(seed)
    rng = np.random.default_rng(seed)
    for _ in range(3000):
        op = int(rng.integers(5))
        if op == 0:
            assert stream.random() == words.u()
        elif op == 1:
            n = int(rng.integers(1, 300))
            assert stream.below(n) == words.r(n)
        elif op == 2:
            assert stream.below(3) - 1 == words.t()
        elif op == 3:
            assert (-1, 1)[stream.below(2)] == words.s()
        else:
            k = int(rng.integers(0, 12))
            assert stream.uniforms(k).tolist() == [words.u() for _ in range(k)]


def test_r1_consumes_nothing() -> None:
    a, b = LegacyStream.seeded(7), LegacyStream.seeded(7)
    assert [a.below(1) for _ in range(10)] == [0] * 10
    assert a.random() == b.random()


def test_seeds_are_32_bit() -> None:
    with pytest.raises(Exception, match="2\\*\\*32"):
        make_stream("evs-legacy", 2**32)


def test_state_round_trips_through_json_mid_stream() -> None:
    stream = LegacyStream.seeded(123)
    for _ in range(777):
        stream.random()
    state = json.loads(json.dumps(stream.state()))
    copy = restore_stream(state)
    assert [copy.random() for _ in range(50)] == [stream.random() for _ in range(50)]
    assert copy.below(17) == stream.below(17)


def legacy(n: int, population: int, seed: int, **family: object) -> StochasticPareto:
    fparams = ARROWBOT.resolve({"segments": n, **family})
    aparams = StochasticPareto.resolve({"population": population, "p_cc": 1.0}, ARROWBOT)
    return StochasticPareto.create(ARROWBOT, fparams, aparams, seed=seed, rng="evs-legacy")


def test_id_counts_random_sparse_and_children() -> None:
    dense = legacy(3, 4, 5)
    first = dense.ask()
    assert [i.local_id for i in first] == [0, 3, 6, 9]
    assert [i.genome_id for i in first] == [0, 1, 2, 3]
    fparams = ARROWBOT.resolve({"segments": 3})
    dense.tell(evaluate(ARROWBOT, [i.genome for i in first], fparams))
    children = dense.ask()
    assert [c.local_id for c in children] == [13 + 2 * k for k in range(len(children))]
    sparse = legacy(3, 4, 5, initial_controllers="sparse")
    assert [i.local_id for i in sparse.ask()] == [0, 5, 10, 15]


def test_stochastic_front_draws_every_ordered_pair_and_repeats_when_empty() -> None:
    fparams = ARROWBOT.resolve({"segments": 3})
    aparams = StochasticPareto.resolve({"population": 4, "p_cc": 0.5}, ARROWBOT)
    algo = StochasticPareto.create(ARROWBOT, fparams, aparams, seed=9, rng="evs-legacy")
    twin = LegacyStream.seeded(9)
    n = 5
    e = np.array([3.0, 2.0, 1.0, 1.0, 4.0])
    c = np.array([1.0, 2.0, 3.0, 1.0, 0.0])
    ids = np.array([0, 3, 6, 9, 12])
    mask = algo._front_mask(e, c, ids)
    twin.uniforms(n * (n - 1))
    assert mask.any()
    assert algo._rng.random() == twin.random()  # exactly n(n-1) draws were made
    # An empty first pass repeats the comparison: 2 n(n-1) draws in all. x = (e 1, c 2, newer),
    # y = (e 1, c 1, older): with (x, y) two-objective and (y, x) single-objective both are
    # dominated; the repeat ignores connections and keeps the newer, x.
    seed = next(s for s in range(1000) if _pair_rules(s) == (True, False))
    x = StochasticPareto.create(ARROWBOT, fparams, aparams, seed=seed, rng="evs-legacy")
    mask = x._front_mask(np.array([1.0, 1.0]), np.array([2.0, 1.0]), np.array([1, 0]))
    assert mask.tolist() == [True, False]
    again = LegacyStream.seeded(seed)
    again.uniforms(4)
    assert x._rng.random() == again.random()


def _pair_rules(seed: int) -> tuple[bool, bool]:
    """Whether the first two draws pick the two-objective rule (u <= p_cc = 0.5)."""
    u = LegacyStream.seeded(seed).uniforms(2)
    return bool(u[0] <= 0.5), bool(u[1] <= 0.5)


def test_golden_first_draws_and_ids_of_a_tiny_run() -> None:
    """N = 2, population 4, seed 1, dense, P_mm = 0.2, P_CC = 1, move: the spec followed by
    hand on raw MT19937 words, step by step, against what evoplat made."""
    n, population = 2, 4
    words = Words(1)
    expected = []
    counter = 0
    for _ in range(population):
        own = counter
        counter += 3  # own, morphology part, controller part
        morphology = [words.r(n + 1) for _ in range(n)]
        controller = [words.t() for _ in range(2 * n * n)]
        expected.append((own, morphology, controller))
    algo = legacy(n, population, 1, p_morphology=0.2)
    initial = algo.ask()
    got = [(i.local_id, list(i.genome.morphology), list(i.genome.controller)) for i in initial]
    assert got == expected
    # The values themselves, written down once from the words above.
    assert got == GOLDEN_INITIAL

    # Generation 1 by hand: evaluate, stable sort by score (= -error, rounded), the front.
    fparams = ARROWBOT.resolve({"segments": n, "p_morphology": 0.2})
    metrics = evaluate(ARROWBOT, [i.genome for i in initial], fparams)
    out0 = algo.tell(metrics)
    score = {
        i.local_id: -float("%.10e" % m["error"]) for i, m in zip(initial, metrics, strict=True)
    }
    cost = {i.local_id: sum(1 for v in i.genome.controller if v) for i in initial}
    order = sorted(score, key=lambda k: score[k])  # stable, worst first
    local_of = {i.genome_id: i.local_id for i in initial}
    assert [local_of[g] for g in out0.population] == order

    def dominated(a: int, b: int) -> bool:
        fa, fb = -score[a], -score[b]
        if fa == fb:
            return a < b if cost[a] == cost[b] else cost[a] > cost[b]
        return fa > fb and cost[a] >= cost[b]

    front = [a for a in order if not any(dominated(a, b) for b in order if b != a)]
    assert [local_of[g] for g in out0.front] == front

    genome_of = {i.local_id: i.genome for i in initial}
    children = []
    while len(children) + len(front) < population:
        parent = front[words.r(len(front))]
        m = list(genome_of[parent].morphology)
        w = list(genome_of[parent].controller)
        roll = words.u()
        if 0 < roll <= 0.2:
            while True:
                pos = words.r(n)
                inc = [-1, 0, 1][words.r(3)]
                old = m[pos]
                m[pos] = min(max(old + inc, 0), n)
                if m[pos] != old:
                    break
        else:
            words.u()
            while True:
                r = words.u()
                zeros = [j for j, v in enumerate(w) if v == 0]
                nonzero = [j for j, v in enumerate(w) if v != 0]
                if r < 0.09999999999999998:
                    if zeros:
                        position = zeros[words.r(len(zeros))]  # the position, then the sign
                        w[position] = words.s()
                        break
                elif r < 0.19999999999999996:
                    if nonzero:
                        w[nonzero[words.r(len(nonzero))]] = 0
                        break
                elif zeros:
                    w[zeros[words.r(len(zeros))]] = 1
                    break
        counter += 2  # the mutated part's id, then the child's own
        children.append((counter - 1, m, w))
    asked = algo.ask()
    assert [(c.local_id, list(c.genome.morphology), list(c.genome.controller)) for c in asked] == (
        children
    )


# MT19937 seeded with 1: the words W() give R(3), R(3) for the morphology and eight T() for the
# controller of each genome in turn; ids 0, 3, 6, 9 (three per random genome).
GOLDEN_INITIAL = [
    (0, [1, 0], [-1, 0, 0, -1, -1, 0, -1, 0]),
    (3, [0, 2], [0, 1, -1, 1, 0, 1, -1, -1]),
    (6, [2, 0], [0, 1, 1, -1, 0, 0, 1, -1]),
    (9, [2, 1], [0, 0, 0, 1, 0, 0, -1, -1]),
]


def test_legacy_runs_resume_exactly_from_state() -> None:
    fparams = ARROWBOT.resolve({"segments": 3, "initial_controllers": "sparse"})
    aparams = StochasticPareto.resolve({"population": 10, "p_cc": 0.3}, ARROWBOT)

    def run(algo: StochasticPareto, generations: int) -> list[tuple]:
        out = []
        for _ in range(generations):
            asked = algo.ask()
            o = algo.tell(evaluate(ARROWBOT, [i.genome for i in asked], fparams))
            out.append((o.population, o.front, [(i.local_id, i.genome) for i in o.new]))
        return out

    straight = run(
        StochasticPareto.create(ARROWBOT, fparams, aparams, seed=3, rng="evs-legacy"), 30
    )
    first = StochasticPareto.create(ARROWBOT, fparams, aparams, seed=3, rng="evs-legacy")
    got = run(first, 12)
    state = json.loads(json.dumps(first.state()))
    members = {m.genome_id: m for m in first._front}
    second = StochasticPareto.restore(
        ARROWBOT, fparams, aparams, state, [members[g] for g in state["front"]]
    )
    got += run(second, 18)
    assert got == straight


def test_genome_type_is_unchanged() -> None:
    assert isinstance(legacy(2, 2, 0).ask()[0].genome, ArrowbotGenome)
