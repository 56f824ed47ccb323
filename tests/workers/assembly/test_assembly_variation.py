"""Assembly initialisation and mutation statistics, [code] and [text] (spec: assembly.md
"Genome"; the draws are documented in evoplat_workers.assembly._variation)."""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Iterable

import numpy as np
import pytest

from evoplat.algorithms import DefaultStream
from evoplat_workers.assembly import Controller, family
from evoplat_workers.assembly._genome import (
    CONNECTION_KINDS,
    check,
    connection_count,
    decode,
    encode,
)
from evoplat_workers.assembly._variation import (
    POSSIBLE_CONNECTIONS,
    empty_controller,
    normal,
)

SAMPLES = 20_000


def params(**kw: object) -> dict[str, object]:
    return family.resolve(kw)


def close_to(count: float, total: int, p: float) -> bool:
    """Within five standard deviations of the binomial expectation."""
    sd = (total * p * (1 - p)) ** 0.5
    return bool(abs(count - total * p) <= 5 * sd + 1)


class ScriptedStream:
    """A stand-in stream that returns given uniforms in order (and fails when they run out)."""

    def __init__(self, values: Iterable[float]):
        self.values = list(values)
        self.used = 0

    def random(self) -> float:
        value = self.values[self.used]
        self.used += 1
        return value

    def below(self, n: int) -> int:
        if n == 1:
            return 0
        return min(int(self.random() * n), n - 1)

    def uniforms(self, count: int) -> np.ndarray:
        return np.array([self.random() for _ in range(count)])


def full_controller(weight: float = 1.0) -> Controller:
    lists = {
        field: tuple((s, t, weight) for s in range(sources) for t in range(targets))
        for field, sources, targets in CONNECTION_KINDS
    }
    return Controller(tau=(1.0,) * 12, alpha=(1.0,) * 12, initial=(-1.0,) * 12, **lists)


def some_controller() -> Controller:
    return Controller(
        tau=(1.0,) * 12,
        alpha=(1.0,) * 12,
        initial=(-1.0,) * 12,
        sensor_hidden=((0, 0, 1.0), (3, 2, -1.0)),
        hidden_hidden=((1, 1, 0.5),),
        hidden_motor=((6, 4, 2.0),),
    )


def slots(c: Controller) -> set[tuple[str, int, int]]:
    return {(field, s, t) for field, _, _ in CONNECTION_KINDS for s, t, _ in getattr(c, field)}


def weights(c: Controller) -> list[float]:
    return [w for field, _, _ in CONNECTION_KINDS for _, _, w in getattr(c, field)]


# -- initialisation ------------------------------------------------------------------------


def test_random_initialisation_adds_each_connection_with_probability_2_over_sources() -> None:
    stream = DefaultStream.seeded(1)
    p = params()
    total = 4000
    per_slot: Counter[tuple[str, int, int]] = Counter()
    per_list: Counter[str] = Counter()
    for _ in range(total):
        c, op = family.initial(stream, p)
        assert op == "random"
        assert c.tau == (1.0,) * 12 and c.alpha == (1.0,) * 12 and c.initial == (-1.0,) * 12
        check(c)
        per_slot.update(slots(c))
        for field, _, _ in CONNECTION_KINDS:
            per_list[field] += len(getattr(c, field))
        assert set(weights(c)) <= {-1.0, 1.0}
    for field, sources, targets in CONNECTION_KINDS:
        # two inputs of each kind per target on average: 12 per list
        assert close_to(per_list[field], total * sources * targets, 2 / sources)
        assert abs(per_list[field] / total - 12) < 0.3
        for s in range(sources):
            for t in range(targets):
                assert close_to(per_slot[(field, s, t)], total, 2 / sources)


def test_sparse_initialisation_adds_exactly_one_uniform_connection() -> None:
    stream = DefaultStream.seeded(2)
    p = params(initial="sparse")
    seen: Counter[tuple[str, int, int]] = Counter()
    for _ in range(SAMPLES):
        c, op = family.initial(stream, p)
        assert op == "sparse"
        assert connection_count(c) == 1
        assert c.tau == (1.0,) * 12 and c.initial == (-1.0,) * 12
        seen.update(slots(c))
    assert len(seen) == POSSIBLE_CONNECTIONS == 144
    for count in seen.values():
        assert close_to(count, SAMPLES, 1 / 144)


def test_code_weights_are_plus_minus_one_and_text_weights_uniform() -> None:
    stream = DefaultStream.seeded(3)
    code = [
        w
        for _ in range(SAMPLES)
        for w in weights(family.initial(stream, params(initial="sparse"))[0])
    ]
    assert set(code) == {-1.0, 1.0}
    assert close_to(code.count(1.0), SAMPLES, 0.5)
    text = [
        w
        for _ in range(SAMPLES)
        for w in weights(family.initial(stream, params(initial="sparse", weights="text"))[0])
    ]
    assert all(-1.0 <= w < 1.0 for w in text)
    assert len(set(text)) == SAMPLES
    assert abs(float(np.mean(text))) < 0.02
    assert close_to(sum(w < -0.5 for w in text), SAMPLES, 0.25)


def test_scripted_draws_of_sparse_initialisation() -> None:
    # below(144) from 0.5 -> slot 72 = hidden_hidden (1, 0); then the weight draw 0.2 -> -1.
    c, _ = family.initial(ScriptedStream([0.5, 0.2]), params(initial="sparse"))
    assert c.hidden_hidden == ((1, 0, -1.0),) and connection_count(c) == 1
    c, _ = family.initial(ScriptedStream([0.5, 0.8]), params(initial="sparse", weights="text"))
    assert c.hidden_hidden == ((1, 0, 2 * 0.8 - 1),)


# -- mutation operators --------------------------------------------------------------------


def operators(parent: Controller, p: dict[str, object], seed: int) -> Counter[str]:
    stream = DefaultStream.seeded(seed)
    out: Counter[str] = Counter()
    for _ in range(SAMPLES):
        child, op = family.mutate(parent, stream, p)
        out[op] += 1
        n, m = connection_count(parent), connection_count(child)
        if op == "add-connection":
            assert m == n + 1 and slots(parent) < slots(child)
        elif op == "remove-connection":
            assert m == n - 1 and slots(child) < slots(parent)
        else:
            assert slots(child) == slots(parent)
            assert child != parent
    return out


def test_operator_frequencies() -> None:
    out = operators(some_controller(), params(), 4)
    assert close_to(out["change-parameter"], SAMPLES, 0.3)
    assert close_to(out["change-weight"], SAMPLES, 0.4)
    assert close_to(out["add-connection"], SAMPLES, 0.15)
    assert close_to(out["remove-connection"], SAMPLES, 0.15)


def test_impossible_operators_are_redrawn() -> None:
    empty = operators(empty_controller(), params(), 5)
    assert set(empty) == {"change-parameter", "add-connection"}
    assert close_to(empty["change-parameter"], SAMPLES, 0.3 / 0.45)
    full = operators(full_controller(), params(), 6)
    assert set(full) == {"change-parameter", "change-weight", "remove-connection"}
    assert close_to(full["change-parameter"], SAMPLES, 0.3 / 0.85)
    assert close_to(full["change-weight"], SAMPLES, 0.4 / 0.85)
    # Scripted: 0.9 remove (impossible on the empty controller), 0.75 add (slot 0), weight +1.
    stream = ScriptedStream([0.9, 0.75, 0.0, 0.9])
    child, op = family.mutate(empty_controller(), stream, params())
    assert op == "add-connection" and child.sensor_hidden == ((0, 0, 1.0),)
    assert stream.used == 4


def test_changed_connection_and_parameter_are_uniform() -> None:
    stream = DefaultStream.seeded(7)
    parent = some_controller()
    which: Counter[object] = Counter()
    changed_weights = 0
    changed_params = 0
    for _ in range(SAMPLES):
        child, op = family.mutate(parent, stream, params())
        if op == "change-weight":
            changed_weights += 1
            diff = [
                (f, s, t)
                for f, _, _ in CONNECTION_KINDS
                for (s, t, w), (_, _, v) in zip(getattr(parent, f), getattr(child, f), strict=True)
                if w != v
            ]
            assert len(diff) == 1
            which[diff[0]] += 1
        elif op == "change-parameter":
            changed_params += 1
            diff2 = [
                (name, i)
                for name in ("tau", "alpha", "initial")
                for i, (a, b) in enumerate(
                    zip(getattr(parent, name), getattr(child, name), strict=True)
                )
                if a != b
            ]
            assert len(diff2) == 1
            which[diff2[0]] += 1
    for key in slots(parent):
        assert close_to(which[key], changed_weights, 1 / 4)
    for name in ("tau", "alpha", "initial"):
        for i in range(12):
            assert close_to(which[(name, i)], changed_params, 1 / 36)


# -- the change rules ----------------------------------------------------------------------


def test_code_change_halves_doubles_or_flips() -> None:
    stream = DefaultStream.seeded(8)
    parent = Controller(
        **{
            **some_controller().__dict__,
            "sensor_hidden": (),
            "hidden_hidden": (),
            "hidden_motor": ((2, 3, 0.75),),
        }
    )
    out: Counter[float] = Counter()
    for _ in range(SAMPLES):
        child, op = family.mutate(parent, stream, params())
        if op == "change-weight":
            out[child.hidden_motor[0][2]] += 1
    total = sum(out.values())
    assert set(out) == {0.375, 1.5, -0.75}
    for value in out:
        assert close_to(out[value], total, 1 / 3)


def test_code_tau_is_halved_or_doubled_never_flipped() -> None:
    stream = DefaultStream.seeded(9)
    parent = empty_controller()
    tau: Counter[float] = Counter()
    alpha: Counter[float] = Counter()
    for _ in range(SAMPLES):
        child, _ = family.mutate(parent, stream, params())
        if child.tau != parent.tau:
            tau[sum(child.tau) - 11.0] += 1
        if child.alpha != parent.alpha:
            alpha[sum(child.alpha) - 11.0] += 1
    assert set(tau) == {0.5, 2.0}
    assert close_to(tau[0.5], tau.total(), 0.5)
    assert set(alpha) == {0.5, 2.0, -1.0}  # the other parameters do flip
    assert close_to(alpha[-1.0], alpha.total(), 1 / 3)
    # Scripted: change-parameter (0.0), tau of neuron 0 (0.0), flip (0.9) redrawn, double (0.5).
    stream2 = ScriptedStream([0.0, 0.0, 0.9, 0.5])
    child, _ = family.mutate(parent, stream2, params())
    assert child.tau[0] == 2.0 and stream2.used == 4


@pytest.mark.parametrize("mutation", ["code", "text"])
def test_tau_stays_positive_and_every_child_is_valid(mutation: str) -> None:
    stream = DefaultStream.seeded(10)
    p = params(mutation=mutation, weights=mutation)
    genome, _ = family.initial(stream, p)
    for _ in range(3000):
        genome, _ = family.mutate(genome, stream, p)
        check(genome)
        assert min(genome.tau) > 0
    assert decode(encode(genome)) == genome


def test_text_change_adds_a_normal_scaled_by_the_value() -> None:
    stream = DefaultStream.seeded(11)
    parent = Controller(
        **{
            **some_controller().__dict__,
            "sensor_hidden": (),
            "hidden_hidden": (),
            "hidden_motor": ((2, 3, -0.75),),
        }
    )
    z = []
    for _ in range(SAMPLES):
        child, op = family.mutate(parent, stream, params(mutation="text"))
        if op == "change-weight":
            z.append((child.hidden_motor[0][2] + 0.75) / 0.75)
    assert abs(float(np.mean(z))) < 0.05
    assert abs(float(np.std(z)) - 1) < 0.05
    # a weight of 0 stays 0 under [text]: the operator still counts as applied
    zero = Controller(**{**parent.__dict__, "hidden_motor": ((2, 3, 0.0),)})
    child, op = family.mutate(zero, ScriptedStream([0.5, 0.0, 0.3, 0.3]), params(mutation="text"))
    assert op == "change-weight" and child.hidden_motor == ((2, 3, 0.0),)


def test_text_tau_redraws_the_normal_while_not_positive() -> None:
    # change-parameter, tau[0]; first normal: u1 = 0.99 and u2 = 0.5 gives z = -3.03 (tau < 0),
    # redrawn; second: u1 = 0.5, u2 = 0.0 gives z = sqrt(2 ln 2) = 1.177.
    stream = ScriptedStream([0.0, 0.0, 0.99, 0.5, 0.5, 0.0])
    child, _ = family.mutate(empty_controller(), stream, params(mutation="text"))
    assert child.tau[0] == 1.0 + math.sqrt(-2 * math.log(0.5))
    assert stream.used == 6


def test_box_muller_normal() -> None:
    stream = DefaultStream.seeded(12)
    z = np.array([normal(stream) for _ in range(SAMPLES)])
    assert abs(z.mean()) < 0.05 and abs(z.std() - 1) < 0.05
    assert close_to(int((np.abs(z) < 1).sum()), SAMPLES, 0.6827)
    assert normal(ScriptedStream([0.0, 0.0])) == 0.0


# -- determinism ---------------------------------------------------------------------------


def lineage(seed: int, p: dict[str, object]) -> list[tuple[bytes, str]]:
    stream = DefaultStream.seeded(seed)
    genome, op = family.initial(stream, p)
    out = [(encode(genome), op)]
    for _ in range(200):
        genome, op = family.mutate(genome, stream, p)
        out.append((encode(genome), op))
    return out


@pytest.mark.parametrize("variant", ["code", "text"])
def test_same_stream_same_genomes_and_no_other_randomness(variant: str) -> None:
    p = params(mutation=variant, weights=variant)
    np_state = np.random.get_state()
    py_state = random.getstate()
    first = lineage(13, p)
    assert np.random.get_state()[1].tolist() == np_state[1].tolist()  # type: ignore[index]
    assert random.getstate() == py_state
    random.seed(99)
    np.random.seed(99)
    assert lineage(13, p) == first
    assert lineage(14, p) != first
