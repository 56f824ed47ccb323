"""evs-legacy GRN runs: the first draws and ids of a tiny run, followed by hand on raw MT19937
words from grn-replay.md, against what evoplat made."""

from __future__ import annotations

from evoplat.algorithms import StochasticPareto
from evoplat.families import evaluate, load_family

from legacy_words import Words

GRN = load_family("grn")
N, POPULATION, SEED, MU, P = 3, 4, 7, 0.6, 0.25
# The ratio 1 fractions as the original computed them: dF = 0.25, dI = 0.5.
D_F, D_I = 0.25, 0.5


def mutate_node(words: Words, v: list[int], node: int) -> None:
    column = [k * N + node for k in range(N)]

    def delete() -> None:
        nonzero = [s for s in column if v[s]]
        v[nonzero[words.r(len(nonzero))]] = 0

    def insert() -> None:
        zeros = [s for s in column if not v[s]]
        slot = zeros[words.r(len(zeros))]
        v[slot] = -1 if words.u() < 0.5 else 1

    reg = sum(1 for s in column if v[s])
    r = words.u()
    if r < D_F and reg != 0:
        delete()
    elif r < D_I and reg != N:
        insert()
    else:
        if reg != 0:
            delete()
        insert()


def mutate(words: Words, v: list[int]) -> None:
    for node in range(N):
        if words.u() < MU:
            mutate_node(words, v, node)


def test_golden_first_draws_and_ids_of_a_tiny_sparse_pcc_run() -> None:
    fparams = GRN.resolve({"size": N, "initial": "sparse", "node_probability": MU})
    aparams = StochasticPareto.resolve(
        {"population": POPULATION, "p_cc": P, "tie_break": "none"}, GRN
    )
    algo = StochasticPareto.create(GRN, fparams, aparams, seed=SEED, rng="evs-legacy")
    words = Words(SEED)

    # Initial population: own id, L draws of T() thrown away, one unused id, zeros, MUTATE and
    # its id (the one the genome carries).
    counter, expected = 0, []
    for _ in range(POPULATION):
        counter += 2
        for _ in range(N * N):
            words.t()
        v = [0] * (N * N)
        mutate(words, v)
        expected.append((counter, v))
        counter += 1
    initial = algo.ask()
    got = [(i.local_id, list(i.genome.values)) for i in initial]
    assert got == expected
    assert got == GOLDEN_INITIAL

    # Scores, the stable sort (best last), and the P&CC front with a draw for every ordered pair.
    metrics = evaluate(GRN, [i.genome for i in initial], fparams)
    outcome = algo.tell(metrics)
    score = {i.local_id: m["fitness"] for i, m in zip(initial, metrics, strict=True)}
    cost = {i.local_id: sum(1 for x in i.genome.values if x) for i in initial}
    order = sorted(score, key=lambda k: score[k])
    local_of = {i.genome_id: i.local_id for i in initial}
    assert [local_of[g] for g in outcome.population] == order

    def dom2(a: int, b: int) -> bool:
        if -score[a] == -score[b]:
            return a < b if cost[a] == cost[b] else cost[a] > cost[b]
        return -score[a] > -score[b] and cost[a] >= cost[b]

    front = []
    for a in order:
        beaten = False
        for b in order:
            if a == b:
                continue
            if words.u() > P:
                beaten |= score[a] < score[b]  # no id tie-break in 2015
            else:
                beaten |= dom2(a, b)
        if not beaten:
            front.append(a)
    assert [local_of[g] for g in outcome.front] == front

    # Children: a parent drawn from the front (no draw if it has one member), MUTATE, one id.
    genome_of = {i.local_id: list(i.genome.values) for i in initial}
    children = []
    while len(children) + len(front) < POPULATION:
        parent = front[words.r(len(front))]
        v = list(genome_of[parent])
        mutate(words, v)
        children.append((counter, v))
        counter += 1
    asked = algo.ask()
    assert [(c.local_id, list(c.genome.values)) for c in asked] == children


# Seed 7, node probability 0.6: the four sparse genomes (ids 2, 5, 8, 11) after one MUTATE each.
GOLDEN_INITIAL = [
    (2, [0, 0, 0, 0, 0, 0, 1, 0, 1]),
    (5, [0, 0, -1, 0, 0, 0, 0, -1, 0]),
    (8, [0, 0, 0, 0, -1, -1, 0, 0, 0]),
    (11, [0, 0, 0, 0, 0, 0, -1, 0, 1]),
]
