"""The Arrowbot evaluator against the spec's check values and an independent slow version."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

from evoplat.algorithms import DefaultStream
from evoplat.families import load_family
from evoplat_workers.arrowbot import ArrowbotGenome

FAMILY = load_family("arrowbot")

BASELINES = {3: -6.9408767850, 5: -6.0563588899, 10: -5.3115293183}


def params(**kw: object) -> dict[str, object]:
    return FAMILY.resolve(kw)


def baseline_genome(morphology: list[int]) -> ArrowbotGenome:
    """W = I, Y = (J - I) K: the dissertation's baseline controller for this morphology."""
    n = len(morphology)
    j = np.zeros((n, n), dtype=int)
    for i, m in enumerate(morphology):
        if m:
            j[i, m - 1] = 1
    k = np.tril(np.ones((n, n), dtype=int))
    y = (j - np.eye(n, dtype=int)) @ k
    controller = [*np.eye(n, dtype=int).ravel().tolist(), *y.ravel().tolist()]
    return ArrowbotGenome(tuple(morphology), tuple(int(v) for v in controller))


def reference_error(
    genome: ArrowbotGenome,
    *,
    dt: float = 0.1,
    steps: int = 100,
    guard: bool = True,
    error_form: str = "mean-log",
) -> float:
    """A straightforward scalar implementation of spec section 4, written independently."""
    n = genome.segments
    w = [list(genome.controller[r * n : (r + 1) * n]) for r in range(n)]
    y = [list(genome.controller[n * n + r * n : n * n + (r + 1) * n]) for r in range(n)]
    jm = [[1 if genome.morphology[i] == s + 1 else 0 for s in range(n)] for i in range(n)]
    # Phi = Y - W J K, with (J K)[i][c] = sum over s >= c of J[i][s].
    jk = [[sum(jm[i][s] for s in range(c, n)) for c in range(n)] for i in range(n)]
    phi = [
        [y[r][c] - sum(w[r][i] * jk[i][c] for i in range(n)) for c in range(n)] for r in range(n)
    ]
    b6, b3, half = dt / 6, dt / 3, dt / 2
    logs, squares = [], []
    for target in range(n):
        calls = 0
        frozen = False

        def f(s: list[float]) -> list[float]:
            nonlocal calls, frozen
            calls += 1
            if guard and calls % 40 == 0 and max(abs(v) for v in s) >= 100:
                frozen = True
            if frozen:
                return [0.0] * n
            out = []
            for i in range(n):
                acc = float(w[i][target])
                for jj in range(n):
                    acc = acc + phi[i][jj] * s[jj]
                out.append(acc)
            return out

        x = [0.0] * n
        for _ in range(steps):
            k1 = f(x)
            k2 = f([x[i] + half * k1[i] for i in range(n)])
            k3 = f([x[i] + half * k2[i] for i in range(n)])
            k4 = f([x[i] + dt * k3[i] for i in range(n)])
            x = [((b6 * k1[i] + b3 * k2[i]) + (b3 * k3[i] + b6 * k4[i])) + x[i] for i in range(n)]
        acc = 0.0
        s = 0.0
        for i in range(n):
            s += x[i]
            d = (1.0 if i == target else 0.0) - s
            acc += d * d
        squares.append(acc)
        logs.append(-math.log10(acc) if acc > 0 else math.inf)
    if error_form == "mean-log":
        total = logs[0]
        for v in logs[1:]:
            total = total + v
        return -(total / n)
    total = squares[0]
    for v in squares[1:]:
        total = total + v
    return math.log10(total / n)


def random_genomes(n: int, count: int, seed: int = 3, mutations: int = 0) -> list[ArrowbotGenome]:
    stream = DefaultStream.seeded(seed)
    p = params(segments=n)
    out = []
    for _ in range(count):
        g, _ = FAMILY.initial(stream, p)
        for _ in range(mutations):
            g, _ = FAMILY.mutate(g, stream, p)
        out.append(g)
    return out


@pytest.mark.parametrize("n", [3, 5, 10])
def test_baseline_controller_gives_the_published_value_for_every_morphology(n: int) -> None:
    rng = np.random.default_rng(n)
    genomes = [baseline_genome(rng.integers(0, n + 1, n).tolist()) for _ in range(300)]
    genomes.append(baseline_genome(list(range(1, n + 1))))
    genomes.append(baseline_genome([0] * n))
    errors = FAMILY.evaluate_batch(genomes, params(segments=n))["error"]
    assert {f"{e:.10f}" for e in errors} == {f"{BASELINES[n]:.10f}"}


def test_empty_controller_has_error_zero() -> None:
    for n in (1, 3, 5):
        g = ArrowbotGenome((0,) * n, (0,) * (2 * n * n))
        result = FAMILY.evaluate_batch([g], params(segments=n))
        assert result["error"][0] == 0.0
        assert result["connections"][0] == 0.0


@pytest.mark.parametrize("n", [2, 3, 5])
def test_batched_evaluator_equals_the_scalar_reference_bit_for_bit(n: int) -> None:
    genomes = random_genomes(n, 150, seed=n, mutations=2)
    genomes += [baseline_genome(list(range(1, n + 1)))]
    errors = FAMILY.evaluate_batch(genomes, params(segments=n))["error"]
    for g, e in zip(genomes, errors, strict=True):
        assert e == reference_error(g), g


def test_log_mean_form_and_other_steps_equal_the_reference() -> None:
    genomes = random_genomes(3, 40, seed=11, mutations=1)
    p = params(segments=3, error_form="log-mean", dt=0.05, time_span=5.0)
    errors = FAMILY.evaluate_batch(genomes, p)["error"]
    for g, e in zip(genomes, errors, strict=True):
        assert e == reference_error(g, dt=0.05, steps=100, error_form="log-mean")


def test_divergence_guard_freezes_at_the_40th_call() -> None:
    # N = 1, sensor on the base: dr/dt = 1 + r. |x| passes 100 between t = 4 and t = 5, so the
    # guard fires at call 200 (4th stage of step 50) and the state freezes there.
    g = ArrowbotGenome((0,), (1, 1))
    guarded = FAMILY.evaluate_batch([g], params(segments=1))["error"][0]
    x = 0.0
    for step in range(1, 51):
        k1 = 1 + x
        k2 = 1 + (x + 0.05 * k1)
        k3 = 1 + (x + 0.05 * k2)
        stage4 = x + 0.1 * k3
        k4 = 0.0 if step == 50 else 1 + stage4
        if step % 10 == 0 and step < 50:
            assert abs(stage4) < 100
        x = (
            (0.016666666666666666 * k1 + 0.03333333333333333 * k2)
            + (0.03333333333333333 * k3 + 0.016666666666666666 * k4)
        ) + x
    assert abs(stage4) >= 100  # the 200th call's state
    d = 1.0 - x
    assert guarded == math.log10(d * d)
    unguarded = FAMILY.evaluate_batch([g], params(segments=1, divergence_guard=False))["error"][0]
    assert unguarded == pytest.approx(math.log10((math.e**10 - 2) ** 2), rel=1e-4)
    assert guarded == reference_error(g) and unguarded == reference_error(g, guard=False)


def test_a_genomes_result_does_not_depend_on_its_batch() -> None:
    genomes = random_genomes(3, 64, seed=5, mutations=3)
    p = params(segments=3)
    together = FAMILY.evaluate_batch(genomes, p)["error"]
    alone = [FAMILY.evaluate_batch([g], p)["error"][0] for g in genomes]
    shuffled_order = list(reversed(range(len(genomes))))
    shuffled = FAMILY.evaluate_batch([genomes[i] for i in shuffled_order], p)["error"]
    assert together.tolist() == alone
    assert [shuffled[shuffled_order.index(i)] for i in range(len(genomes))] == alone


def test_results_are_identical_in_another_process() -> None:
    genomes = random_genomes(5, 30, seed=9, mutations=2)
    here = FAMILY.evaluate_batch(genomes, params(segments=5))["error"].tolist()
    code = (
        "import pickle, sys\n"
        "from evoplat.families import load_family\n"
        "f = load_family('arrowbot')\n"
        "gs = pickle.loads(sys.stdin.buffer.read())\n"
        "print(repr(f.evaluate_batch(gs, f.resolve({'segments': 5}))['error'].tolist()))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], input=pickle.dumps(genomes), capture_output=True, check=True
    )
    assert eval(proc.stdout.decode()) == here


def test_connections_count_nonzero_entries() -> None:
    g = ArrowbotGenome((1, 2), (1, 0, -1, 0, 0, 0, 1, 1))
    assert FAMILY.evaluate_batch([g], params(segments=2))["connections"][0] == 4.0
    assert g.connections == 4


def test_rk4_constants_are_the_compiled_originals() -> None:
    assert 0.1 / 6 == 0.016666666666666666
    assert 0.1 / 3 == 0.03333333333333333
    assert 0.1 / 2 == 0.05


def test_mu_both_forms() -> None:
    front = [ArrowbotGenome((1, 2, 0, 5, 1), (0,) * 50), ArrowbotGenome((2, 2, 3, 4, 5), (0,) * 50)]
    assert FAMILY.summarize(front, params(segments=5)) == {"mu_l1": 1.0, "mu_hamming": 1.0}
    front = [ArrowbotGenome((1, 2, 3, 0, 0), (0,) * 50)]
    assert FAMILY.summarize(front, params(segments=5)) == {"mu_l1": 0.0, "mu_hamming": 2.0}
