"""The GRN family: Boolean gene regulatory networks evolved for a point attractor
(dissertation appendix A.1; spec: grn.md).

[code] (the original programs, default) and [text] (the dissertation) differ in: the sign of
zero (``sign_of_zero``), which connections a node's mutation changes (``mutation_axis``) and
what an impossible operation does (``impossible``). See docs/fidelity.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from evoplat.families import Family, MetricSpec, Params, ParamSpec, RandomStream
from evoplat_workers.grn import _dynamics, _genome, _modularity, _variation
from evoplat_workers.grn._genome import GrnGenome

__all__ = ["MAX_GENES", "MAX_STEPS", "GrnFamily", "GrnGenome", "family"]

# Limits (docs/job-files.md#limits), far above appendix A.1's N = 30 and 20 updates.
MAX_GENES = 64
"""The largest N (``size``): a genome holds N² weights."""
MAX_STEPS = 1_000_000
"""The most updates per perturbed start (``steps``)."""


class GrnFamily(Family[GrnGenome]):
    """Boolean networks s(t+1) = sigma(A s(t)) that should settle into a target attractor."""

    name: ClassVar[str] = "grn"
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec("size", "int", 10, "N, the number of genes", minimum=1, maximum=MAX_GENES),
        ParamSpec(
            "initial",
            "str",
            "random",
            "random: every weight uniform in {-1, 0, 1}; sparse: one mutation of the empty network",
            choices=("random", "sparse"),
        ),
        ParamSpec(
            "node_probability",
            "float",
            0.05,
            "probability that a mutation changes a given node",
            minimum=0.0,
            maximum=1.0,
        ),
        ParamSpec(
            "p_density_preserving",
            "float",
            0.5,
            "probability that a node's operation is density-preserving (delete, then insert)",
            minimum=0.0,
            maximum=1.0,
        ),
        ParamSpec(
            "insert_delete_ratio",
            "float",
            1.0,
            "p_insert / p_delete of the other operations",
            minimum=0.0,
        ),
        ParamSpec(
            "mutation_axis",
            "str",
            "column",
            "column [code]: a node's operation changes its influence on the others; row "
            "[text]: its inputs",
            choices=("column", "row"),
        ),
        ParamSpec(
            "impossible",
            "str",
            "fall-through",
            "fall-through [code]: an impossible delete or insert turns into the possible one; "
            "skip [text]: the node is left unchanged",
            choices=("fall-through", "skip"),
        ),
        ParamSpec(
            "sign_of_zero",
            "str",
            "negative",
            "sigma(0): negative [code] (-1) or positive [text] (+1)",
            choices=("negative", "positive"),
        ),
        ParamSpec(
            "steps",
            "int",
            20,
            "updates per perturbed start at most",
            minimum=1,
            maximum=MAX_STEPS,
        ),
        ParamSpec(
            "targets",
            "str",
            "alternating",
            "alternating: s' = (-1, 1, -1, ...); alternating-both: that and its negation "
            "(fitness is the mean over targets)",
            choices=("alternating", "alternating-both"),
        ),
        ParamSpec(
            "score_format",
            "str",
            "repr",
            'what selection compares: "repr" the exact fitness (the evaluator\'s numpy >= '
            '1.14), "12g" fitness rounded to 12 significant digits (2015 data)',
            choices=("repr", "12g"),
        ),
        ParamSpec(
            "modularity",
            "str",
            "all",
            "all: Q of every genome (a metric); best: Q of each generation's best genome only "
            "(best_q in the summary; the metric q is NaN), much cheaper for large N",
            choices=("all", "best"),
        ),
    )
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("fitness", "max", "1 - exp(-3 g): how reliably the target attractor is reached"),
        MetricSpec("connections", "min", "nonzero weights"),
        MetricSpec("density", None, "connections / N^2"),
        MetricSpec("q", None, "Louvain modularity of the undirected graph"),
    )
    objectives: ClassVar[tuple[str, ...]] = ("fitness", "connections")
    legacy_rng: ClassVar[bool] = True
    population_order: ClassVar[str] = "front-first"
    evaluation_params: ClassVar[tuple[str, ...] | None] = (
        "size",
        "sign_of_zero",
        "steps",
        "targets",
        "modularity",
    )

    def selection_format(self, metric: str, params: Params) -> str | None:
        if metric == "fitness" and params["score_format"] == "12g":
            return "%.12g"
        return super().selection_format(metric, params)

    def encode(self, genome: GrnGenome, params: Params) -> bytes:
        return _genome.encode(genome)

    def decode(self, data: bytes, params: Params) -> GrnGenome:
        return _genome.decode(data, params["size"])

    def to_json(self, genome: GrnGenome, params: Params) -> dict[str, Any]:
        return _genome.to_json(genome)

    def from_json(self, obj: Any, params: Params) -> GrnGenome:
        return _genome.from_json(obj, params["size"])

    def initial(self, rng: RandomStream, params: Params) -> tuple[GrnGenome, str]:
        return _variation.initial(rng, params)

    def mutate(self, genome: GrnGenome, rng: RandomStream, params: Params) -> tuple[GrnGenome, str]:
        return _variation.mutate(genome, rng, params)

    def evaluate_batch(self, genomes: Sequence[GrnGenome], params: Params) -> dict[str, np.ndarray]:
        n: int = params["size"]
        count = len(genomes)
        if count == 0:
            return {m.name: np.zeros(0) for m in self.metrics}
        matrices = np.frombuffer(b"".join(g.cells for g in genomes), dtype=np.int8).reshape(
            count, n, n
        )
        fitness = _dynamics.fitness(
            matrices,
            targets=params["targets"],
            steps=params["steps"],
            zero_is_positive=params["sign_of_zero"] == "positive",
        )
        connections = np.count_nonzero(matrices.reshape(count, n * n), axis=1).astype(np.float64)
        if params["modularity"] == "all":
            q = np.array([self.q(g) for g in genomes])
        else:
            q = np.full(count, np.nan)
        return {
            "fitness": fitness,
            "connections": connections,
            "density": connections / (n * n),
            "q": q,
        }

    def q(self, genome: GrnGenome) -> float:
        """The genome's modularity (Louvain seeded from its bytes)."""
        return _modularity.modularity(
            genome.values, genome.size, _modularity.seed_of(bytes((genome.size,)) + genome.cells)
        )

    def summarize(
        self, front: Sequence[GrnGenome], params: Params, best: GrnGenome | None = None
    ) -> dict[str, float]:
        if params["modularity"] == "best" and best is not None:
            return {"best_q": self.q(best)}
        return {}

    def legacy_ids(self, operator: str) -> tuple[int, int]:
        # grn-replay.md "Ids": a random genome takes 1 id, a sparse one 3 and carries the third,
        # every child exactly 1.
        if operator == "init-sparse":
            return (3, 2)
        return (1, 0)


family = GrnFamily()
"""The registered instance (entry point ``evoplat.families: grn``)."""
