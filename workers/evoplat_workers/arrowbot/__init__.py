"""The Arrowbot family (dissertation chapters 2 and 3; spec: arrowbot.md).

[code] (the original programs, default) and [text] (the dissertation) differ in three places,
each a parameter: ``modify`` (zero-to-one vs flip-sign), ``error_form`` (mean-log vs log-mean) and
``divergence_guard`` (on vs off). See docs/fidelity.md.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from evoplat.families import Family, MetricSpec, ParamError, Params, ParamSpec, RandomStream
from evoplat_workers.arrowbot import _evaluate, _genome, _variation
from evoplat_workers.arrowbot._genome import ArrowbotGenome

__all__ = ["MAX_SEGMENTS", "MAX_STEPS", "ArrowbotFamily", "ArrowbotGenome", "family"]

_PROBABILITY_TOLERANCE = 1e-9

# Limits (docs/job-files.md#limits), far above the dissertation's N = 10 and 100 steps.
MAX_SEGMENTS = 40
"""The largest N (``segments``): the genome holds N x N controller and sensor matrices."""
MAX_STEPS = 1_000_000
"""The most RK4 steps (``time_span / dt``) of one evaluation."""


class ArrowbotFamily(Family[ArrowbotGenome]):
    """Arrowbots: N stacked segments, N target sensors, a ternary linear controller."""

    name: ClassVar[str] = "arrowbot"
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec(
            "segments", "int", 3, "N, the number of segments", minimum=1, maximum=MAX_SEGMENTS
        ),
        ParamSpec(
            "p_morphology",
            "float",
            None,
            "P_mm, the probability that a mutation changes the morphology "
            "(default 0.2; 0 with fixed_morphology)",
            minimum=0.0,
            maximum=1.0,
            nullable=True,
        ),
        ParamSpec(
            "morphology_mutation",
            "str",
            "move",
            "move: one sensor moves by one segment; jump: the whole morphology is redrawn",
            choices=("move", "jump"),
        ),
        ParamSpec(
            "initial_controllers",
            "str",
            "dense",
            "dense: entries uniform in {-1, 0, 1}; sparse: one mutation of the empty controller",
            choices=("dense", "sparse"),
        ),
        ParamSpec(
            "fixed_morphology",
            "int_list",
            None,
            "if set, every genome has this morphology and it never mutates: a list of N "
            'segment numbers, "identity" (J = I, sensor i on segment i) or "base" (J = 0)',
            minimum=0,
            nullable=True,
            words=("identity", "base"),
        ),
        ParamSpec(
            "p_insert",
            "float",
            None,
            "controller mutation: probability of inserting a connection "
            "(default 1 - p_modify - p_delete)",
            minimum=0.0,
            maximum=1.0,
            nullable=True,
        ),
        ParamSpec(
            "p_delete",
            "float",
            None,
            "controller mutation: probability of deleting a connection "
            "(default (1 - p_modify) / (insert_delete_ratio + 1))",
            minimum=0.0,
            maximum=1.0,
            nullable=True,
        ),
        ParamSpec(
            "insert_delete_ratio",
            "float",
            1.0,
            "p_insert / p_delete when they are not given (the original's mutInsDelRatio)",
            minimum=0.0,
        ),
        ParamSpec(
            "p_modify",
            "float",
            0.8,
            'controller mutation: probability of "modify" (chapter 3: 0.8; chapter 2: 0.5)',
            minimum=0.0,
            maximum=1.0,
        ),
        ParamSpec(
            "modify",
            "str",
            "zero-to-one",
            "zero-to-one [code]: a zero entry becomes +1; flip-sign [text]: a connection "
            "changes sign",
            choices=("zero-to-one", "flip-sign"),
        ),
        ParamSpec(
            "error_form",
            "str",
            "mean-log",
            "mean-log [code]: mean over targets of log10 E_k; log-mean [text]: log10 of the mean",
            choices=("mean-log", "log-mean"),
        ),
        ParamSpec(
            "divergence_guard",
            "bool",
            True,
            "[code] freeze a run whose state reaches 100 at every 40th right-hand-side call",
        ),
        ParamSpec("time_span", "float", 10.0, "simulated time per run", minimum=1e-9),
        ParamSpec("dt", "float", 0.1, "RK4 time step", minimum=1e-9),
    )
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec(
            "error",
            "min",
            "log10 pointing error (the dissertation's log10 E)",
            selection_format="%.10e",
        ),
        MetricSpec("connections", "min", "connection cost: nonzero controller entries"),
    )
    objectives: ClassVar[tuple[str, ...]] = ("error", "connections")
    legacy_rng: ClassVar[bool] = True
    evaluation_params: ClassVar[tuple[str, ...] | None] = (
        "segments",
        "error_form",
        "divergence_guard",
        "time_span",
        "dt",
    )

    def resolve(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        params = super().resolve(raw)
        fixed = params["fixed_morphology"]
        n = params["segments"]
        if fixed == "identity":
            fixed = params["fixed_morphology"] = list(range(1, n + 1))
        elif fixed == "base":
            fixed = params["fixed_morphology"] = [0] * n
        if params["p_morphology"] is None:
            params["p_morphology"] = 0.0 if fixed is not None else 0.2
        modify = params["p_modify"]
        # The original's expressions, evaluated the same way: with modify = 0.8 and ratio 1
        # both are 0.09999999999999998 and the delete threshold 0.19999999999999996 (replay §3).
        if params["p_delete"] is None:
            if params["p_insert"] is None:
                params["p_delete"] = (1.0 - modify) / (params["insert_delete_ratio"] + 1)
            else:
                params["p_delete"] = 1.0 - modify - params["p_insert"]
        if params["p_insert"] is None:
            params["p_insert"] = 1.0 - modify - params["p_delete"]
        for key in ("p_insert", "p_delete"):
            if not 0.0 <= params[key] <= 1.0:
                raise ParamError(
                    key,
                    "a probability",
                    has_got=False,
                    detail=f"comes out as {params[key]!r}: with p_modify = {modify!r} the "
                    "given p_insert or p_delete must be at most 1 - p_modify",
                )
        total = params["p_insert"] + params["p_delete"] + modify
        if abs(total - 1.0) > _PROBABILITY_TOLERANCE:
            raise ParamError(
                "p_insert",
                "p_insert + p_delete + p_modify = 1",
                has_got=False,
                detail=f"p_insert + p_delete + p_modify must be 1, got {total!r}",
            )
        return params

    def check(self, params: Params) -> None:
        n = params["segments"]
        fixed = params["fixed_morphology"]
        if fixed is not None:
            if isinstance(fixed, list) and (len(fixed) != n or any(not 0 <= m <= n for m in fixed)):
                raise ParamError(
                    "fixed_morphology", f"a list of {n} integers in 0..{n} (N = segments)", fixed
                )
            if params["p_morphology"] not in (None, 0.0):
                raise ParamError(
                    "p_morphology",
                    "0 when fixed_morphology is set",
                    params["p_morphology"],
                )
        if params["dt"] > params["time_span"]:
            raise ParamError("dt", "a step no longer than time_span", params["dt"])
        steps = params["time_span"] / params["dt"]
        if steps > MAX_STEPS:
            raise ParamError(
                "time_span",
                f"at most {MAX_STEPS} steps of dt",
                has_got=False,
                detail=f"time_span / dt = {steps:.6g} RK4 steps, more than the limit of "
                f"{MAX_STEPS} (docs/job-files.md#limits)",
            )

    def encode(self, genome: ArrowbotGenome, params: Params) -> bytes:
        return _genome.encode(genome)

    def decode(self, data: bytes, params: Params) -> ArrowbotGenome:
        return _genome.decode(data, params["segments"])

    def to_json(self, genome: ArrowbotGenome, params: Params) -> dict[str, Any]:
        return _genome.to_json(genome)

    def from_json(self, obj: Any, params: Params) -> ArrowbotGenome:
        return _genome.from_json(obj, params["segments"])

    def initial(self, rng: RandomStream, params: Params) -> tuple[ArrowbotGenome, str]:
        return _variation.initial(rng, params)

    def mutate(
        self, genome: ArrowbotGenome, rng: RandomStream, params: Params
    ) -> tuple[ArrowbotGenome, str]:
        return _variation.mutate(genome, rng, params)

    def evaluate_batch(
        self, genomes: Sequence[ArrowbotGenome], params: Params
    ) -> dict[str, np.ndarray]:
        return _evaluate.evaluate_batch(genomes, params)

    def summarize(
        self, front: Sequence[ArrowbotGenome], params: Params, best: ArrowbotGenome | None = None
    ) -> dict[str, float]:
        return _evaluate.summarize(front, params)

    def legacy_ids(self, operator: str) -> tuple[int, int]:
        # arrowbot-replay.md section 2: a random genome takes 3 ids (its own first, then one
        # per part), a sparse one 5 (its own first), a child 2 (the part's, then its own).
        if operator == "init-dense":
            return (3, 0)
        if operator == "init-sparse":
            return (5, 0)
        return (2, 1)


family = ArrowbotFamily()
"""The registered instance (entry point ``evoplat.families: arrowbot``)."""
