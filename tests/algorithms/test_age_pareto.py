"""P&TSM (age-pareto): ages, the deterministic front on (performance, age), resume."""

from __future__ import annotations

import json

from evoplat.algorithms import AgePareto, load_algorithm
from evoplat.families import evaluate, load_family

from stubs import family as counting

FP = counting.resolve({})


def make(population: int = 8, seed: int = 1) -> AgePareto:
    params = AgePareto.resolve({"population": population}, counting)
    return AgePareto.create(counting, FP, params, seed=seed, rng="default")


def step(algo: AgePareto):  # type: ignore[no-untyped-def]
    asked = algo.ask()
    return asked, algo.tell(evaluate(counting, [i.genome for i in asked], FP))


def test_it_is_registered_and_uses_the_first_objective() -> None:
    assert load_algorithm("age-pareto") is AgePareto
    params = AgePareto.resolve({}, counting)
    assert params["objective"] == "error" and params["population"] == 100
    grn = load_family("grn")
    assert AgePareto.resolve({}, grn)["objective"] == "fitness"


def test_ages_count_generations_since_the_last_mutation() -> None:
    algo = make()
    _, out0 = step(algo)
    assert set(algo._ages.values()) == {0}  # the initial population: age 0
    assert set(algo._ages) == set(out0.front)
    survivors = dict(algo._ages)
    children, out1 = step(algo)
    for gid in out1.front:
        if gid in survivors:
            assert algo._ages[gid] == survivors[gid] + 1
        else:
            assert algo._ages[gid] == 1 and any(c.genome_id == gid for c in children)
    assert "front_mean_age" in out1.summary


def test_the_front_is_the_deterministic_pareto_front_on_performance_and_age() -> None:
    algo = make(population=10, seed=3)
    for _ in range(6):
        _, out = step(algo)
    members = {m.genome_id: m for m in algo._front}
    assert set(members) == set(out.front)
    error = {g: members[g].metrics["error"] for g in out.front}
    ages = {g: algo._ages[g] for g in out.front}
    local = {g: members[g].local_id for g in out.front}
    for a in out.front:
        for b in out.front:
            if a != b:
                dominated = (error[a] > error[b] and ages[a] >= ages[b]) or (
                    error[a] == error[b]
                    and (ages[a] > ages[b] or (ages[a] == ages[b] and local[a] < local[b]))
                )
                assert not dominated


def test_it_resumes_exactly() -> None:
    straight = make(seed=7)
    expected = [step(straight)[1] for _ in range(15)]
    first = make(seed=7)
    got = [step(first)[1] for _ in range(6)]
    state = json.loads(json.dumps(first.state()))
    members = {m.genome_id: m for m in first._front}
    params = AgePareto.resolve({"population": 8}, counting)
    second = AgePareto.restore(counting, FP, params, state, [members[g] for g in state["front"]])
    got += [step(second)[1] for _ in range(9)]
    assert [(o.population, o.front, [i.genome for i in o.new]) for o in got] == [
        (o.population, o.front, [i.genome for i in o.new]) for o in expected
    ]


def test_front_first_order_puts_survivors_before_children_on_ties() -> None:
    params = AgePareto.resolve({"population": 4, "population_order": "front-first"}, counting)
    algo = AgePareto.create(counting, FP, params, seed=2, rng="default")
    asked = algo.ask()
    same = {"error": 1.0, "connections": 0.0, "score": -1.0}
    algo.tell([same] * len(asked))
    front = list(algo._front)
    children = algo.ask()
    out = algo.tell([same] * len(children))
    assert list(out.population) == [m.genome_id for m in front] + [c.genome_id for c in children]
