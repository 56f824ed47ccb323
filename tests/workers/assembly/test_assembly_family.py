"""The assembly family object, its parameters and the scaffolding coefficient functions
(spec: assembly.md "Fitness" and "Meta-evolution of scaffolding")."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from collections import Counter

import pytest

from evoplat.algorithms import DefaultStream
from evoplat.errors import GenomeFormatError, ParamError
from evoplat.families import evaluate, load_family
from evoplat_workers import assembly
from evoplat_workers.assembly import (
    Controller,
    SimOptions,
    coefficients_from_json,
    family,
    mutate_coefficients,
    random_coefficients,
    scaffolded_fitness,
)

COMPONENTS = (
    "f_p",
    "f_p_ungated",
    "f_l",
    "f_x",
    "f_a",
    "f_f",
    "f_c",
    "v_max",
    "ep_final",
    "ep_min",
)


def close_to(count: int, total: int, p: float) -> bool:
    sd = (total * p * (1 - p)) ** 0.5
    return bool(abs(count - total * p) <= 5 * sd + 1)


# -- the family ----------------------------------------------------------------------------


def test_public_names() -> None:
    assert set(assembly.__all__) == {
        "AssemblyFamily",
        "Controller",
        "MAX_STEPS",
        "MAX_SUBSTEPS",
        "SimOptions",
        "coefficients_from_json",
        "family",
        "mutate_coefficients",
        "random_coefficients",
        "scaffolded_fitness",
    }
    assert family.name == "assembly"
    assert family.cacheable


def test_registered_as_an_entry_point() -> None:
    assert load_family("assembly") is family


def test_metrics_and_objectives() -> None:
    names = [m.name for m in family.metrics]
    assert names == [*COMPONENTS, "connections"]
    assert family.metric("f_p").goal == "max"
    assert family.metric("v_max").goal == "min"
    assert family.metric("connections").goal == "min"
    assert family.objectives == ("f_p",)


def test_every_simulator_option_is_a_parameter_with_its_code_default() -> None:
    p = family.resolve({})
    options = family.sim_options(p)
    assert options == SimOptions()
    for f in dataclasses.fields(SimOptions):
        if f.name != "tanh_sensors":
            assert p[f.name] == f.default
    assert p["initial"] == "random"
    assert p["weights"] == p["mutation"] == p["sensor_input"] == "code"
    assert p["steps"] == 1040 and p["dt"] == 0.05 and p["substeps"] == 2
    text = family.resolve({"sensor_input": "text", "f_p_form": "best", "steps": 20})
    assert family.sim_options(text) == SimOptions(tanh_sensors=True, f_p_form="best", steps=20)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ParamError, match="one of"):
        family.resolve({"positioning_error": "cubed"})
    with pytest.raises(ParamError, match="initial"):
        family.resolve({"initial": "dense"})
    with pytest.raises(ParamError, match="steps"):
        family.resolve({"steps": 0})
    with pytest.raises(ParamError, match="unknown key"):
        family.resolve({"tanh_sensors": True})  # it is sensor_input


def test_evaluation_parameters_are_the_simulator_options_only() -> None:
    evaluation = set(family.evaluation_params or ())
    assert {"initial", "weights", "mutation"}.isdisjoint(evaluation)
    assert evaluation == {s.name for s in family.params} - {"initial", "weights", "mutation"}
    base = family.resolve({})
    key = family.evaluation_key
    assert key(base) == key(family.resolve({"mutation": "text", "initial": "sparse"}))
    assert key(base) != key(family.resolve({"sensor_input": "text"}))
    assert key(base) != key(family.resolve({"substeps": 4}))


def test_codec_through_the_family() -> None:
    p = family.resolve({})
    genome, _ = family.initial(DefaultStream.seeded(1), p)
    assert family.decode(family.encode(genome, p), p) == genome
    assert family.from_json(family.to_json(genome, p), p) == genome
    with pytest.raises(GenomeFormatError):
        family.decode(b"\x01", p)
    with pytest.raises(GenomeFormatError):
        family.from_json({"controller": 1}, p)


def test_summarize() -> None:
    p = family.resolve({})
    genome, _ = family.initial(DefaultStream.seeded(2), p)
    out = family.summarize([genome, genome], p, best=Controller.empty())
    assert out == {"front_size": 2.0, "best_connections": 0.0}


def test_importing_the_family_does_not_import_pybullet() -> None:
    code = "import sys, evoplat_workers.assembly; assert 'pybullet' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_empty_batch_needs_no_simulator() -> None:
    out = family.evaluate_batch([], family.resolve({}))
    assert set(out) == {m.name for m in family.metrics}
    assert all(v.shape == (0,) for v in out.values())


# -- coefficients --------------------------------------------------------------------------


def test_random_coefficients_are_powers_of_two_from_minus_4_to_4() -> None:
    stream = DefaultStream.seeded(3)
    exponents: Counter[int] = Counter()
    trials = 4000
    for _ in range(trials):
        alpha = random_coefficients(stream)
        assert len(alpha) == 5
        for a in alpha:
            k = math.log2(a)
            assert k == int(k) and -4 <= k <= 4
            exponents[int(k)] += 1
    assert set(exponents) == set(range(-4, 5))
    for k in range(-4, 5):
        assert close_to(exponents[k], 5 * trials, 1 / 9)


def test_mutate_coefficients_halves_or_doubles_one() -> None:
    stream = DefaultStream.seeded(4)
    alpha = (1.0, 2.0, 0.5, 4.0, 0.25)
    which: Counter[int] = Counter()
    up = 0
    for _ in range(5000):
        child = mutate_coefficients(alpha, stream, bounded=False)
        diff = [i for i in range(5) if child[i] != alpha[i]]
        assert len(diff) == 1
        i = diff[0]
        assert child[i] in (alpha[i] * 2, alpha[i] / 2)
        up += child[i] > alpha[i]
        which[i] += 1
    assert close_to(up, 5000, 0.5)
    for i in range(5):
        assert close_to(which[i], 5000, 0.2)


def test_unbounded_coefficients_leave_the_range_and_bounded_ones_do_not() -> None:
    stream = DefaultStream.seeded(5)
    alpha: tuple[float, ...] = (16.0,) * 5
    escaped = any(max(mutate_coefficients(alpha, stream)) == 32.0 for _ in range(50))
    assert escaped  # [code]: unbounded
    for _ in range(2000):
        alpha = mutate_coefficients(alpha, stream, bounded=True)
        assert all(2.0**-4 <= a <= 2.0**4 for a in alpha)
    low = (2.0**-4,) * 5
    for _ in range(200):
        assert all(
            a == 2.0**-3 for a in mutate_coefficients(low, stream, bounded=True) if a != low[0]
        )
    with pytest.raises(ValueError, match="outside"):
        mutate_coefficients((32.0, 1.0, 1.0, 1.0, 1.0), stream, bounded=True)
    with pytest.raises(ValueError, match="5 finite positive"):
        mutate_coefficients((1.0, 1.0), stream)


def test_scaffolded_fitness() -> None:
    metrics = dict.fromkeys(COMPONENTS, 0.0)
    metrics.update(f_p=0.0, f_p_ungated=100.0, f_l=1.0, f_x=2.0, f_a=3.0, f_f=4.0, f_c=5.0)
    alpha = (1.0, 0.5, 2.0, 0.25, 4.0)
    assert scaffolded_fitness(metrics, alpha) == 100 + 1 + 1 + 6 + 1 + 20
    assert scaffolded_fitness(metrics, (0.0,) * 5) == 100.0
    with pytest.raises(ValueError):
        scaffolded_fitness(metrics, (1.0, -1.0, 1.0, 1.0, 1.0))


def test_coefficients_from_json() -> None:
    assert coefficients_from_json({"coefficients": [1, 2, 4, 8, 16], "controller": {}}) == (
        1.0,
        2.0,
        4.0,
        8.0,
        16.0,
    )
    assert coefficients_from_json({"controller": {}}) is None
    assert coefficients_from_json([1, 2]) is None
    with pytest.raises(GenomeFormatError, match="coefficients"):
        coefficients_from_json({"coefficients": "1"})


# -- one real evaluation -------------------------------------------------------------------


@pytest.mark.slow
def test_two_genomes_through_evaluate_batch() -> None:
    p = family.resolve({"steps": 40})
    stream = DefaultStream.seeded(6)
    genomes = [Controller.empty(), family.initial(stream, p)[0]]
    rows = evaluate(family, genomes, p)
    assert len(rows) == 2
    for row, genome in zip(rows, genomes, strict=True):
        assert set(row) == {m.name for m in family.metrics}
        assert all(math.isfinite(v) for v in row.values())
        assert row["connections"] == sum(
            len(getattr(genome, f)) for f in ("sensor_hidden", "hidden_hidden", "hidden_motor")
        )
        assert 0 <= row["f_p"] <= row["f_p_ungated"] + 1e-9
    assert evaluate(family, genomes[1:], p) == rows[1:]  # independent of the batch
