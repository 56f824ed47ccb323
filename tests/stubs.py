"""A cheap stand-in family for testing algorithms and the driver without physics."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from evoplat.families import (
    Family,
    GenomeFormatError,
    Metrics,
    MetricSpec,
    Params,
    ParamSpec,
    RandomStream,
    Scaffolding,
)


class CountingFamily(Family[tuple[int, int]]):
    """Genome (a, b): error = |a - target| + b / 10, connections = b."""

    name: ClassVar[str] = "counting"
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec("target", "int", 7, "the best a"),
        ParamSpec("fail_on", "int", -1, "evaluation raises for genomes with this a"),
        ParamSpec("fail_always", "bool", False, "evaluation always raises"),
        ParamSpec("fail_mutate_on", "int", -(10**9), "mutation raises for parents with this a"),
    )
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("error", "min", "distance", selection_format="%.10e"),
        MetricSpec("connections", "min", "b"),
        MetricSpec("score", "max", "-error"),
    )
    objectives: ClassVar[tuple[str, ...]] = ("error", "connections")

    def encode(self, genome: tuple[int, int], params: Params) -> bytes:
        return f"{genome[0]},{genome[1]}".encode()

    def decode(self, data: bytes, params: Params) -> tuple[int, int]:
        try:
            a, b = data.decode().split(",")
            return int(a), int(b)
        except ValueError:
            raise GenomeFormatError("counting genome: expected b'a,b'") from None

    def to_json(self, genome: tuple[int, int], params: Params) -> dict[str, Any]:
        return {"a": genome[0], "b": genome[1]}

    def from_json(self, obj: Any, params: Params) -> tuple[int, int]:
        return int(obj["a"]), int(obj["b"])

    def initial(self, rng: RandomStream, params: Params) -> tuple[tuple[int, int], str]:
        return (rng.below(20), rng.below(5)), "init"

    def mutate(
        self, genome: tuple[int, int], rng: RandomStream, params: Params
    ) -> tuple[tuple[int, int], str]:
        if genome[0] == params["fail_mutate_on"]:
            raise RuntimeError(f"cannot mutate a = {genome[0]}")
        if rng.random() < 0.5:
            return (genome[0] + rng.below(3) - 1, genome[1]), "step-a"
        return (genome[0], max(0, genome[1] + rng.below(3) - 1)), "step-b"

    def evaluate_batch(
        self, genomes: Sequence[tuple[int, int]], params: Params
    ) -> dict[str, np.ndarray]:
        if params["fail_always"] or any(g[0] == params["fail_on"] for g in genomes):
            raise ValueError(f"cannot evaluate a = {params['fail_on']}")
        _flaky(genomes)
        a = np.array([g[0] for g in genomes], dtype=float)
        b = np.array([g[1] for g in genomes], dtype=float)
        error = np.abs(a - params["target"]) + b / 10
        return {"error": error, "connections": b, "score": -error}


FLAKY = "EVOPLAT_STUB_FLAKY"
"""``A:N``: evaluating a genome with a = A raises the first N times in each process (a
transient failure, set in the environment so that the job and its seeds stay the same)."""
_flaky_raised: dict[int, int] = {}


def _flaky(genomes: Sequence[tuple[int, int]]) -> None:
    setting = os.environ.get(FLAKY)
    if not setting:
        return
    a, times = (int(x) for x in setting.split(":"))
    if any(g[0] == a for g in genomes) and _flaky_raised.get(a, 0) < times:
        _flaky_raised[a] = _flaky_raised.get(a, 0) + 1
        raise OSError(f"transient failure evaluating a = {a}")


family = CountingFamily()


class _StubScaffolding(Scaffolding):
    """F_S = base + a0 * near + a1 * small; the goal is ``goal``; size is ``connections``."""

    primary = "goal"
    size = "connections"

    def random_coefficients(self, rng: RandomStream) -> tuple[float, ...]:
        return tuple(2.0 ** (rng.below(9) - 4) for _ in range(2))

    def mutate_coefficients(
        self, coefficients: tuple[float, ...], rng: RandomStream, bounded: bool
    ) -> tuple[float, ...]:
        i = rng.below(2)
        factor = 2.0 if rng.below(2) else 0.5
        return tuple(c * factor if j == i else c for j, c in enumerate(coefficients))

    def fixed_coefficients(self) -> tuple[float, ...]:
        return (1.0, 1.0)

    def scaffolded(self, metrics: Metrics, coefficients: tuple[float, ...]) -> float:
        return (
            metrics["base"] + coefficients[0] * metrics["near"] + coefficients[1] * metrics["small"]
        )


class ScaffoldedFamily(CountingFamily):
    """The counting genome (a, b) with scaffolded fitness: goal = max(0, 5 - |a - target|)
    (0 when b > 3: a "collision gate"), base = the goal before the gate, near = 1 / (1 + |a|),
    small = 1 / (1 + b), connections = b."""

    name: ClassVar[str] = "scaffolded"
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("goal", "max", "gated"),
        MetricSpec("base", "max", "ungated"),
        MetricSpec("near", "max", "a component"),
        MetricSpec("small", "max", "another component"),
        MetricSpec("connections", "min", "b"),
    )
    objectives: ClassVar[tuple[str, ...]] = ("goal",)
    scaffolded: ClassVar[bool] = True

    def scaffolding(self, params: Params) -> Scaffolding:
        return _StubScaffolding()

    def evaluate_batch(
        self, genomes: Sequence[tuple[int, int]], params: Params
    ) -> dict[str, np.ndarray]:
        a = np.array([g[0] for g in genomes], dtype=float)
        b = np.array([g[1] for g in genomes], dtype=float)
        base = np.maximum(0.0, 5.0 - np.abs(a - params["target"]))
        return {
            "goal": np.where(b > 3, 0.0, base),
            "base": base,
            "near": 1.0 / (1.0 + np.abs(a)),
            "small": 1.0 / (1.0 + b),
            "connections": b,
        }


scaffolded = ScaffoldedFamily()


EVALUATING = "EVOPLAT_STUB_EVALUATING"
"""A file path: the slow family appends a line to it at every ``evaluate_batch`` call, so that a
test can wait until a process is evaluating (e.g. measuring evaluation cost) instead of
sleeping a guessed time."""


class SlowFamily(CountingFamily):
    """The counting genome, whose evaluation takes ``seconds_per_genome`` per genome."""

    name: ClassVar[str] = "slow"
    params: ClassVar[tuple[ParamSpec, ...]] = (
        *CountingFamily.params,
        ParamSpec("seconds_per_genome", "float", 0.0, "evaluation time per genome", minimum=0.0),
    )

    def evaluate_batch(
        self, genomes: Sequence[tuple[int, int]], params: Params
    ) -> dict[str, np.ndarray]:
        mark = os.environ.get(EVALUATING)
        if mark:
            with open(mark, "a", encoding="utf-8") as out:
                out.write(f"{len(genomes)}\n")
        time.sleep(params["seconds_per_genome"] * len(genomes))
        return super().evaluate_batch(genomes, params)


slow = SlowFamily()
