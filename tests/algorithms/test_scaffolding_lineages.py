"""The scaffolding meta-evolution (scaffolding-lineages): its bookkeeping - lineages, ages,
the (F_P, age) elite, per-lineage champions, new lineages and turning, the fixed controls,
the sparsity bias - and its exact resume, on a cheap stand-in family with scaffolded fitness
(tests/stubs.py ``scaffolded``)."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest

from evoplat.algorithms import Individual, Outcome, ScaffoldingLineages, load_algorithm
from evoplat.errors import ParamError
from evoplat.families import evaluate

from stubs import family as counting
from stubs import scaffolded

FP = scaffolded.resolve({})
SCAFFOLD = scaffolded.scaffolding(FP)


def make(seed: int = 3, **params: Any) -> ScaffoldingLineages:
    resolved = ScaffoldingLineages.resolve({"population": 12, **params}, scaffolded)
    return ScaffoldingLineages.create(scaffolded, FP, resolved, seed=seed, rng="default")


def step(algo: ScaffoldingLineages) -> tuple[list[Individual], Outcome]:
    asked = algo.ask()
    return asked, algo.tell(evaluate(scaffolded, [i.genome for i in asked], FP))


def run(algo: ScaffoldingLineages, generations: int) -> list[tuple[Outcome, dict[str, Any]]]:
    """Outcomes with the state after each (JSON round trip, as the store keeps it)."""
    out = []
    for _ in range(generations):
        _, outcome = step(algo)
        out.append((outcome, json.loads(json.dumps(algo.state()))))
    return out


def members(algo: ScaffoldingLineages) -> dict[int, Individual]:
    return {m.genome_id: m for m in algo._population}


def f_s(m: Individual, state: dict[str, Any]) -> float:
    coefficients = tuple(state["lineages"][str(m.lineage_id)]["coefficients"])
    return SCAFFOLD.scaffolded(m.metrics or {}, coefficients)


def test_it_is_registered_and_needs_a_scaffolded_family() -> None:
    assert load_algorithm("scaffolding-lineages") is ScaffoldingLineages
    params = ScaffoldingLineages.resolve({}, scaffolded)
    assert params["population"] == 100 and params["new_lineage_every"] == 50
    assert params["turning"] == "none" and params["coefficients"] == "evolved"
    with pytest.raises(ParamError, match="scaffolded fitness"):
        ScaffoldingLineages.resolve({}, counting)
    with pytest.raises(ParamError, match="turning"):
        ScaffoldingLineages.resolve({"turning": "sideways"}, scaffolded)


def test_the_initial_population_is_one_lineage() -> None:
    algo = make()
    asked, outcome = step(algo)
    assert len(asked) == 12 and {m.lineage_id for m in asked} == {0}
    assert all(m.parent_id is None and m.birth_generation == 0 for m in asked)
    (lineage,) = outcome.lineages
    assert (lineage.lineage_id, lineage.born_generation, lineage.origin) == (0, 0, "initial")
    assert lineage.ended_generation is None
    alpha = lineage.data["coefficients"]
    assert len(alpha) == 2 and all(math.log2(a) in range(-4, 5) for a in alpha)
    assert set(outcome.population) == {m.genome_id for m in asked}


def test_elite_lineages_ages_and_champions_every_generation() -> None:
    algo = make(new_lineage_every=4, turning="smooth")
    history = run(algo, 1)
    for _ in range(40):
        before = members(algo)
        state_before = history[-1][1]
        elite_before = set(state_before["elite"])
        g = algo.generation
        outcome, state = run(algo, 1)[0]
        history.append((outcome, state))
        after = members(algo)
        # The population stays the same size.
        assert len(outcome.population) == 12
        # Lineages without an elite member are discarded; the others live on with a champion.
        alive = {before[i].lineage_id for i in elite_before}
        for lineage in outcome.lineages:
            if lineage.ended_generation is not None:
                assert lineage.ended_generation == g
                assert lineage.lineage_id not in alive
        for lid in alive:
            pool = [m for m in before.values() if m.lineage_id == lid]
            champion = max(pool, key=lambda m: (f_s(m, state_before), m.genome_id))
            assert champion.genome_id in after
        assert {m.lineage_id for m in after.values()} <= alive | {
            ln.lineage_id for ln in outcome.lineages if ln.born_generation == g
        }
        # Elite members survive; every new genome's parent was in the previous population.
        assert elite_before <= set(after)
        for m in outcome.new:
            assert m.parent_id is None or m.parent_id in before
        # Ages: generations since the lineage was born.
        for lid, v in state["lineages"].items():
            assert v["age"] == g - v["born"], lid
        # The front is the (F_P max, age min) front of the new population, newest per point.
        points = {
            i: (after[i].metrics["goal"], state["lineages"][str(after[i].lineage_id)]["age"])  # type: ignore[index]
            for i in after
        }
        expected = set()
        for i, (goal, age) in points.items():
            dominated = any(
                (g2 >= goal and a2 <= age and (g2, a2) != (goal, age))
                or ((g2, a2) == (goal, age) and j > i)
                for j, (g2, a2) in points.items()
            )
            if not dominated:
                expected.add(i)
        assert set(outcome.front) == expected
        assert outcome.best_id in after
        best_goal = max(after[i].metrics["goal"] for i in after)  # type: ignore[index]
        assert after[outcome.best_id].metrics["goal"] == best_goal  # type: ignore[index]
    # The run did discard lineages and kept several at once (the checks above were not idle).
    assert any(ln.ended_generation is not None for o, _ in history for ln in o.lineages)
    assert max(o.summary["lineages"] for o, _ in history) >= 2


def test_new_lineages_every_m_generations_with_smooth_turning() -> None:
    algo = make(new_lineage_every=3, turning="smooth")
    history = run(algo, 13)
    born = [
        (ln, o.generation) for o, _ in history for ln in o.lineages if ln.ended_generation is None
    ]
    founded = [(ln, g) for ln, g in born if g > 0]
    assert [g for _, g in founded] == [3, 6, 9, 12]
    # Alternately a random genome with random coefficients, or a selected genome copied into
    # the new lineage with its lineage's coefficients mutated by one factor of 2.
    assert [ln.origin for ln, _ in founded] == ["random", "coefficients-mutated"] * 2
    coefficients = {ln.lineage_id: ln.data["coefficients"] for ln, _ in born}
    for ln, g in founded:
        (outcome, _) = history[g]
        (first,) = [m for m in outcome.new if m.lineage_id == ln.lineage_id]
        if ln.origin == "random":
            assert first.parent_id is None and ln.parent_lineage_id is None
        else:
            assert first.operator == "lineage-copy" and first.parent_id is not None
            old = coefficients[ln.parent_lineage_id]  # type: ignore[index]
            ratios = sorted(a / b for a, b in zip(ln.data["coefficients"], old, strict=True))
            assert ratios in ([0.5, 1.0], [1.0, 2.0])


def test_abrupt_turning_draws_fresh_coefficients_for_a_selected_genome() -> None:
    algo = make(new_lineage_every=2, turning="abrupt")
    history = run(algo, 9)
    founded = [ln for o, _ in history[1:] for ln in o.lineages if ln.ended_generation is None]
    assert [ln.origin for ln in founded] == ["random", "coefficients-redrawn"] * 2
    assert all(ln.parent_lineage_id is not None for ln in founded[1::2])


def test_no_turning_makes_random_lineages_only() -> None:
    history = run(make(new_lineage_every=2), 9)
    founded = [ln for o, _ in history[1:] for ln in o.lineages if ln.ended_generation is None]
    assert len(founded) == 4 and {ln.origin for ln in founded} == {"random"}


@pytest.mark.parametrize("mode", ["ones", "random-fixed"])
def test_the_fixed_controls_keep_one_lineage_and_its_coefficients(mode: str) -> None:
    history = run(make(new_lineage_every=2, coefficients=mode), 12)
    assert [len(o.lineages) for o, _ in history] == [1] + [0] * 11
    alpha = history[0][0].lineages[0].data["coefficients"]
    if mode == "ones":
        assert alpha == [1.0, 1.0]
    for _, state in history:
        assert list(state["lineages"]) == ["0"]
        assert state["lineages"]["0"]["coefficients"] == alpha


def test_the_sparsity_bias_takes_each_lineages_fs_size_front() -> None:
    algo = make(sparsity_bias=True, new_lineage_every=3)
    run(algo, 1)
    for _ in range(15):
        before, state_before = members(algo), json.loads(json.dumps(algo.state()))
        elite = set(state_before["elite"])
        outcome = run(algo, 1)[0][0]
        after = members(algo)
        for lid in {before[i].lineage_id for i in elite}:
            pool = [m for m in before.values() if m.lineage_id == lid]
            front = [
                m
                for m in pool
                if not any(
                    (f_s(o, state_before) >= f_s(m, state_before))
                    and (o.metrics["connections"] <= m.metrics["connections"])  # type: ignore[index]
                    and (
                        (f_s(o, state_before), o.metrics["connections"])  # type: ignore[index]
                        != (f_s(m, state_before), m.metrics["connections"])  # type: ignore[index]
                        or o.genome_id > m.genome_id
                    )
                    for o in pool
                )
            ]
            assert {m.genome_id for m in front} <= set(after)
            # Parents come only from the lineage fronts.
            parents = {m.parent_id for m in outcome.new if m.lineage_id == lid}
            assert parents <= {m.genome_id for m in front} | {None}


def test_a_restored_run_continues_exactly() -> None:
    params = {"new_lineage_every": 3, "turning": "smooth"}
    reference = run(make(**params), 20)
    algo = make(**params)
    run(algo, 9)
    state = json.loads(json.dumps(algo.state()))
    held = members(algo)
    restored = ScaffoldingLineages.restore(
        scaffolded,
        FP,
        ScaffoldingLineages.resolve({"population": 12, **params}, scaffolded),
        state,
        [held[i] for i in ScaffoldingLineages.required_members(state)],
    )
    rest = run(restored, 11)
    assert [o for o, _ in rest] == [o for o, _ in reference[9:]]
    assert [s for _, s in rest] == [s for _, s in reference[9:]]


def test_the_same_seed_gives_the_same_run_and_another_seed_another() -> None:
    a = [o for o, _ in run(make(seed=5, new_lineage_every=2), 8)]
    b = [o for o, _ in run(make(seed=5, new_lineage_every=2), 8)]
    c = [o for o, _ in run(make(seed=6, new_lineage_every=2), 8)]
    assert a == b and a != c
