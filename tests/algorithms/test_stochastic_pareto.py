"""The stochastic Pareto algorithm: dominance rules, ties, the empty front, resume."""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import pytest

from evoplat.algorithms import StochasticPareto
from evoplat.errors import ParamError
from evoplat.families import evaluate, load_family

from stubs import family as counting

ARROWBOT = load_family("arrowbot")


class FixedStream:
    """A stream whose uniform blocks are given in advance."""

    def __init__(self, blocks: Sequence[Sequence[float]]):
        self.blocks = [np.array(b, dtype=float) for b in blocks]
        self.drawn = 0

    def random(self) -> float:
        raise AssertionError("no scalar draws expected")

    def below(self, n: int) -> int:
        raise AssertionError("no scalar draws expected")

    def uniforms(self, count: int) -> np.ndarray:
        block = self.blocks.pop(0)
        assert len(block) == count
        self.drawn += count
        return block


def algorithm(p_cc: float = 1.0, tie_break: str = "id", stream: object = None) -> StochasticPareto:
    params = StochasticPareto.resolve(
        {"population": 10, "p_cc": p_cc, "tie_break": tie_break}, counting
    )
    algo = StochasticPareto.create(counting, counting.resolve({}), params, seed=1, rng="default")
    if stream is not None:
        algo._rng = stream  # type: ignore[assignment]
    return algo


def front(algo: StochasticPareto, e: list[float], c: list[float], ids: list[int]) -> list[int]:
    mask = algo._front_mask(np.array(e), np.array(c), np.array(ids))
    return [i for i, keep in enumerate(mask.tolist()) if keep]


def test_two_objective_front() -> None:
    a = algorithm()
    assert front(a, [3, 2, 1], [1, 2, 3], [0, 1, 2]) == [0, 1, 2]
    assert front(a, [3, 2, 1], [1, 3, 2], [0, 1, 2]) == [0, 2]
    assert front(a, [3, 2, 1], [1, 2, 0], [0, 1, 2]) == [2]
    # Equal error: more connections is dominated; a full tie: the older one is dominated.
    assert front(a, [1, 1], [2, 1], [0, 1]) == [1]
    assert front(a, [1, 1], [1, 1], [5, 3]) == [0]
    # Equal connections, worse error: dominated.
    assert front(a, [2, 1], [1, 1], [0, 1]) == [1]


def test_single_objective_rule_with_and_without_id_ties() -> None:
    # p_cc = 0: every draw u > 0 picks the single-objective rule.
    ones = [[0.5] * 6]
    a = algorithm(p_cc=0.0, stream=FixedStream(ones))
    assert front(a, [2, 1, 1], [0, 5, 9], [0, 1, 2]) == [2]
    b = algorithm(p_cc=0.0, tie_break="none", stream=FixedStream(ones))
    assert front(b, [2, 1, 1], [0, 5, 9], [0, 1, 2]) == [1, 2]


def test_draws_pick_the_rule_per_ordered_pair() -> None:
    # Pairs in order (0,1), (1,0): u > p_cc means single objective.
    # Genome 0 (e=1, c=5) vs 1 (e=2, c=1): neither dominates under two objectives;
    # 1 is dominated by 0 under one objective.
    two_then_one = FixedStream([[0.1, 0.9]])
    a = algorithm(p_cc=0.5, stream=two_then_one)
    assert front(a, [1, 2], [5, 1], [0, 1]) == [0]
    both_two = FixedStream([[0.1, 0.2]])
    b = algorithm(p_cc=0.5, stream=both_two)
    assert front(b, [1, 2], [5, 1], [0, 1]) == [0, 1]
    assert two_then_one.drawn == both_two.drawn == 2


def test_empty_front_repeats_with_connections_ignored() -> None:
    # x = (e 1, c 2, newer), y = (e 1, c 1, older). (x, y) two-objective: x dominated (more
    # connections); (y, x) single-objective: y dominated (older). The front is empty, so the
    # comparison is repeated with c = 0 (n(n-1) more draws): the newest best remains.
    stream = FixedStream([[0.1, 0.9], [0.3, 0.7]])
    a = algorithm(p_cc=0.5, stream=stream)
    assert front(a, [1, 1], [2, 1], [1, 0]) == [0]
    assert stream.drawn == 4 and not stream.blocks


def test_deterministic_front_draws_nothing() -> None:
    stream = FixedStream([])
    a = algorithm(p_cc=1.0, stream=stream)
    assert front(a, [1, 2, 3], [3, 2, 1], [0, 1, 2]) == [0, 1, 2]
    assert stream.drawn == 0


def test_selection_compares_errors_rounded_to_11_significant_digits() -> None:
    a = algorithm()
    e = [a._objectives[0].for_selection(v) for v in (-6.94087678501, -6.94087678502)]
    assert e[0] == e[1]
    assert front(a, e, [1, 1], [0, 1]) == [1]
    assert front(a, [-6.94087678501, -6.94087678502], [1, 1], [0, 1]) == [1]


def test_generations() -> None:
    algo = algorithm()
    asked = algo.ask()
    assert [i.genome_id for i in asked] == list(range(10))
    assert all(i.parent_id is None and i.lineage_id == i.genome_id for i in asked)
    out = algo.tell(evaluate(counting, [i.genome for i in asked], counting.resolve({})))
    errors = {i.genome_id: i.metrics["error"] for i in out.new}
    assert [errors[g] for g in out.population] == sorted(errors.values(), reverse=True)
    assert out.best_id == out.population[-1]
    assert out.summary["best_error"] == min(errors.values())
    front_ids = set(out.front)
    children = algo.ask()
    assert len(children) == 10 - len(out.front)
    assert [c.genome_id for c in children] == list(range(10, 10 + len(children)))
    assert all(c.parent_id in front_ids and c.birth_generation == 1 for c in children)
    by_id = {i.genome_id: i for i in out.new}
    assert all(c.lineage_id == by_id[c.parent_id].lineage_id for c in children)
    out2 = algo.tell(evaluate(counting, [c.genome for c in children], counting.resolve({})))
    assert set(out2.population) == front_ids | {c.genome_id for c in children}


def test_a_full_front_stops_variation() -> None:
    params = StochasticPareto.resolve({"population": 3}, counting)
    algo = StochasticPareto.create(counting, counting.resolve({}), params, seed=1, rng="default")
    algo.ask()
    # Three genomes on a trade-off curve: all on the front.
    metrics = [
        {"error": 3.0, "connections": 1.0, "score": -3.0},
        {"error": 2.0, "connections": 2.0, "score": -2.0},
        {"error": 1.0, "connections": 3.0, "score": -1.0},
    ]
    out = algo.tell(metrics)
    assert len(out.front) == 3
    assert algo.ask() == []
    assert algo.tell([]).population == out.population


def run_generations(algo: StochasticPareto, n: int) -> list[tuple]:
    fp = counting.resolve({})
    outs = []
    for _ in range(n):
        asked = algo.ask()
        out = algo.tell(evaluate(counting, [i.genome for i in asked], fp))
        outs.append(
            (
                out.population,
                out.front,
                out.best_id,
                [(i.genome_id, i.parent_id, i.genome, i.operator) for i in out.new],
            )
        )
    return outs


@pytest.mark.parametrize("p_cc", [1.0, 0.3])
def test_state_and_restore_continue_exactly(p_cc: float) -> None:
    params = StochasticPareto.resolve({"population": 10, "p_cc": p_cc}, counting)
    fp = counting.resolve({})
    straight = StochasticPareto.create(counting, fp, params, seed=42, rng="default")
    expected = run_generations(straight, 12)

    first = StochasticPareto.create(counting, fp, params, seed=42, rng="default")
    got = run_generations(first, 5)
    state = first.state()
    members = {i.genome_id: i for i in first._front}
    state = json.loads(json.dumps(state))  # it must survive JSON
    restored = StochasticPareto.restore(
        counting, fp, params, state, [members[g] for g in StochasticPareto.required_members(state)]
    )
    got += run_generations(restored, 7)
    assert got == expected


def test_objectives_are_checked() -> None:
    with pytest.raises(ParamError, match="objectives"):
        StochasticPareto.resolve({"objectives": ["error", "nope"]}, counting)
    with pytest.raises(ParamError, match="exactly two"):
        StochasticPareto.resolve({"objectives": ["error"]}, counting)
    p = StochasticPareto.resolve({"objectives": ["score", "connections"]}, counting)
    assert p["objectives"] == ["score", "connections"]
    assert StochasticPareto.resolve({}, ARROWBOT)["objectives"] == ["error", "connections"]


def test_a_maximised_objective_is_negated() -> None:
    params = StochasticPareto.resolve(
        {"population": 4, "objectives": ["score", "connections"]}, counting
    )
    algo = StochasticPareto.create(counting, counting.resolve({}), params, seed=3, rng="default")
    asked = algo.ask()
    out = algo.tell(evaluate(counting, [i.genome for i in asked], counting.resolve({})))
    scores = {i.genome_id: i.metrics["score"] for i in out.new}
    assert [scores[g] for g in out.population] == sorted(scores.values())
