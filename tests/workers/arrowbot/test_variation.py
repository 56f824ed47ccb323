"""Arrowbot initialisation and mutation: each variant's statistics (spec: "Mutation")."""

from __future__ import annotations

from collections import Counter

import pytest

from evoplat.algorithms import DefaultStream
from evoplat.errors import EvoplatError, GenomeFormatError, ParamError
from evoplat.families import load_family
from evoplat_workers.arrowbot import ArrowbotGenome
from evoplat_workers.arrowbot._genome import decode, encode, from_json, to_json

FAMILY = load_family("arrowbot")
SAMPLES = 20_000


def params(**kw: object) -> dict[str, object]:
    return FAMILY.resolve(kw)


def close_to(count: int, total: int, p: float) -> bool:
    """Within five standard deviations of the binomial expectation."""
    sd = (total * p * (1 - p)) ** 0.5
    return abs(count - total * p) <= 5 * sd + 1


def mixed(n: int = 3) -> ArrowbotGenome:
    """A genome with both zero and nonzero controller entries."""
    return ArrowbotGenome(
        (1, 0, 3)[:n] + (0,) * max(0, n - 3), tuple(((i % 3) - 1) for i in range(2 * n * n))
    )


def test_defaults_follow_the_original_code() -> None:
    p = params()
    assert p["p_insert"] == 0.09999999999999998 == (1 - 0.8) / 2
    assert p["p_insert"] + p["p_delete"] == 0.19999999999999996
    assert p["p_morphology"] == 0.2
    assert params(fixed_morphology=[1, 2, 3])["p_morphology"] == 0.0


def test_bad_parameter_combinations_are_refused() -> None:
    with pytest.raises(ParamError, match="fixed_morphology"):
        params(fixed_morphology=[1, 2])
    with pytest.raises(ParamError, match="p_morphology"):
        params(fixed_morphology=[1, 2, 3], p_morphology=0.2)
    with pytest.raises(ParamError, match="must be 1"):
        params(p_insert=0.5, p_delete=0.5, p_modify=0.5)
    with pytest.raises(ParamError, match="unknown key"):
        params(segmnets=3)
    with pytest.raises(ParamError, match="one of"):
        params(morphology_mutation="teleport")


def test_code_mutation_mostly_adds_connections_and_never_flips() -> None:
    stream = DefaultStream.seeded(1)
    p = params(p_morphology=0.0)
    parent = mixed()
    ops: Counter[str] = Counter()
    for _ in range(SAMPLES):
        child, op = FAMILY.mutate(parent, stream, p)
        ops[op] += 1
        diff = [(a, b) for a, b in zip(parent.controller, child.controller, strict=True) if a != b]
        assert len(diff) == 1
        ((before, after),) = diff
        if op == "controller-modify":
            assert (before, after) == (0, 1)
        elif op == "controller-insert":
            assert before == 0 and after in (-1, 1)
        else:
            assert op == "controller-delete" and before != 0 and after == 0
        assert child.morphology == parent.morphology
    assert close_to(ops["controller-insert"], SAMPLES, 0.1)
    assert close_to(ops["controller-delete"], SAMPLES, 0.1)
    assert close_to(ops["controller-modify"], SAMPLES, 0.8)


def test_text_mutation_flips_signs() -> None:
    stream = DefaultStream.seeded(2)
    p = params(p_morphology=0.0, modify="flip-sign")
    parent = mixed()
    ops: Counter[str] = Counter()
    for _ in range(SAMPLES // 4):
        child, op = FAMILY.mutate(parent, stream, p)
        ops[op] += 1
        if op == "controller-flip":
            (i,) = [
                i
                for i, (a, b) in enumerate(zip(parent.controller, child.controller, strict=True))
                if a != b
            ]
            assert child.controller[i] == -parent.controller[i] != 0
    assert close_to(ops["controller-flip"], SAMPLES // 4, 0.8)


def test_impossible_operations_are_redrawn() -> None:
    stream = DefaultStream.seeded(3)
    p = params(p_morphology=0.0)
    empty = ArrowbotGenome((0, 0, 0), (0,) * 18)
    full = ArrowbotGenome((0, 0, 0), (1,) * 18)
    empty_ops = Counter(FAMILY.mutate(empty, stream, p)[1] for _ in range(SAMPLES // 2))
    full_ops = Counter(FAMILY.mutate(full, stream, p)[1] for _ in range(2000))
    assert set(empty_ops) == {"controller-insert", "controller-modify"}
    assert close_to(empty_ops["controller-insert"], SAMPLES // 2, 1 / 9)
    assert full_ops == {"controller-delete": 2000}
    flip = params(p_morphology=0.0, modify="flip-sign")
    assert {FAMILY.mutate(empty, stream, flip)[1] for _ in range(500)} == {"controller-insert"}
    nothing = params(p_morphology=0.0, p_insert=0.0, p_delete=1.0, p_modify=0.0)
    with pytest.raises(EvoplatError, match="no controller mutation is possible"):
        FAMILY.mutate(empty, stream, nothing)


def test_chapter_two_probabilities() -> None:
    stream = DefaultStream.seeded(4)
    p = params(p_morphology=0.0, p_modify=0.5)
    assert p["p_insert"] == p["p_delete"] == 0.25
    ops = Counter(FAMILY.mutate(mixed(), stream, p)[1] for _ in range(SAMPLES))
    assert close_to(ops["controller-insert"], SAMPLES, 0.25)
    assert close_to(ops["controller-delete"], SAMPLES, 0.25)


def test_morphology_move_changes_one_sensor_by_one() -> None:
    stream = DefaultStream.seeded(5)
    p = params(p_morphology=1.0)
    parent = ArrowbotGenome((0, 3, 2), (0,) * 18)
    moved: Counter[int] = Counter()
    for _ in range(SAMPLES // 2):
        child, op = FAMILY.mutate(parent, stream, p)
        assert op == "morphology-move" and child.controller == parent.controller
        diff = [i for i in range(3) if child.morphology[i] != parent.morphology[i]]
        assert len(diff) == 1
        (i,) = diff
        assert abs(child.morphology[i] - parent.morphology[i]) == 1
        assert 0 <= child.morphology[i] <= 3
        moved[i] += 1
    # A try picks a sensor and a step in {-1, 0, +1}; sensor 0 (on the base) and sensor 1 (on
    # the top) can move one way only, sensor 2 both ways: 1/9, 1/9 and 2/9 per try.
    for i, p_i in enumerate((0.25, 0.25, 0.5)):
        assert close_to(moved[i], SAMPLES // 2, p_i)


def test_morphology_jump_redraws_everything_uniformly() -> None:
    stream = DefaultStream.seeded(6)
    p = params(p_morphology=1.0, morphology_mutation="jump")
    values: Counter[int] = Counter()
    for _ in range(SAMPLES // 4):
        child, op = FAMILY.mutate(mixed(), stream, p)
        assert op == "morphology-jump"
        values.update(child.morphology)
    total = 3 * (SAMPLES // 4)
    for v in range(4):
        assert close_to(values[v], total, 0.25)


def test_probability_of_a_morphology_mutation() -> None:
    stream = DefaultStream.seeded(7)
    ops = Counter(
        FAMILY.mutate(mixed(), stream, params(p_morphology=0.2))[1] for _ in range(SAMPLES)
    )
    assert close_to(ops["morphology-move"], SAMPLES, 0.2)
    never = Counter(
        FAMILY.mutate(mixed(), stream, params(p_morphology=0.0))[1] for _ in range(2000)
    )
    assert not any(op.startswith("morphology") for op in never)


def test_initial_genomes() -> None:
    stream = DefaultStream.seeded(8)
    dense = params(segments=3)
    counts: Counter[int] = Counter()
    for _ in range(2000):
        g, op = FAMILY.initial(stream, dense)
        assert op == "init-dense" and len(g.controller) == 18
        counts.update(g.controller)
    for v in (-1, 0, 1):
        assert close_to(counts[v], 2000 * 18, 1 / 3)
    sparse = params(segments=3, initial_controllers="sparse")
    signs: Counter[int] = Counter()
    for _ in range(SAMPLES // 2):
        g, op = FAMILY.initial(stream, sparse)
        nonzero = [v for v in g.controller if v]
        assert op == "init-sparse" and len(nonzero) == 1
        signs[nonzero[0]] += 1
    # [code] modify sets +1; insert (1 in 9 of the possible draws) gives +-1 evenly.
    assert close_to(signs[1], SAMPLES // 2, 17 / 18)
    fixed = params(segments=3, fixed_morphology=[1, 2, 3])
    assert {FAMILY.initial(stream, fixed)[0].morphology for _ in range(50)} == {(1, 2, 3)}


def test_codecs_round_trip() -> None:
    stream = DefaultStream.seeded(9)
    p = params(segments=4)
    for _ in range(200):
        g, _ = FAMILY.initial(stream, p)
        assert decode(encode(g), 4) == g
        assert from_json(to_json(g), 4) == g
        assert FAMILY.decode(FAMILY.encode(g, p), p) == g
    assert len(encode(g)) == 1 + 4 + 32


def test_bad_genomes_are_refused_with_a_clear_message() -> None:
    with pytest.raises(GenomeFormatError, match="bytes"):
        decode(b"\x03\x01", 3)
    with pytest.raises(GenomeFormatError, match="morphology"):
        from_json({"morphology": [1, 2], "controller": [0] * 18}, 3)
    with pytest.raises(GenomeFormatError, match="-1, 0 or 1"):
        from_json({"morphology": [1, 2, 3], "controller": [2] * 18}, 3)
    with pytest.raises(GenomeFormatError, match="keys"):
        from_json([1, 2, 3], 3)
    with pytest.raises(GenomeFormatError, match="out of range"):
        decode(bytes([3, 1, 2, 9, *([1] * 18)]), 3)


def test_giving_one_of_insert_and_delete_derives_the_other() -> None:
    assert params(p_insert=0.15)["p_delete"] == pytest.approx(0.05)
    assert params(p_delete=0.15)["p_insert"] == pytest.approx(0.05)
    p = params(p_modify=0.5, insert_delete_ratio=3.0)
    assert (p["p_insert"], p["p_delete"]) == (0.375, 0.125)


def test_a_derived_probability_out_of_range_is_refused() -> None:
    with pytest.raises(ParamError, match="at most 1 - p_modify"):
        params(p_insert=0.3)
    with pytest.raises(ParamError, match="at most 1 - p_modify"):
        params(p_delete=0.5)
