"""Initial genomes and mutation (spec: arrowbot.md, "Mutation" and "Initial population").

The draw sequence is the original evolution server's (arrowbot-replay.md §3) in every RNG mode,
so that replaying an original run only swaps the random stream.
"""

from __future__ import annotations

from evoplat.families import EvaluationError, Params, RandomStream
from evoplat_workers.arrowbot._genome import ArrowbotGenome


def initial(rng: RandomStream, params: Params) -> tuple[ArrowbotGenome, str]:
    """A genome of the initial population.

    Morphology: each sensor uniform on 0..N (or ``fixed_morphology``). Controller ``dense``:
    each entry uniform in {-1, 0, 1}; ``sparse``: the dense draws are made and thrown away (as
    the original did), then an all-zero controller gets one controller mutation.
    """
    n: int = params["segments"]
    morphology = tuple(rng.below(n + 1) for _ in range(n))
    fixed = params["fixed_morphology"]
    if fixed is not None:
        morphology = tuple(fixed)
    controller = tuple(rng.below(3) - 1 for _ in range(2 * n * n))
    if params["initial_controllers"] == "dense":
        return ArrowbotGenome(morphology, controller), "init-dense"
    sparse, _ = mutate_controller((0,) * (2 * n * n), rng, params)
    return ArrowbotGenome(morphology, sparse), "init-sparse"


def mutate(genome: ArrowbotGenome, rng: RandomStream, params: Params) -> tuple[ArrowbotGenome, str]:
    """Mutate exactly one part: the morphology with probability P_mm, else the controller."""
    roll = rng.random()
    # The original walked a running sum over [P_mm, 1 - P_mm] with a strict lower bound, so a
    # roll of exactly 0 (and every roll when P_mm = 0) mutates the controller.
    if 0.0 < roll <= params["p_morphology"]:
        if params["morphology_mutation"] == "move":
            return _move_sensor(genome, rng), "morphology-move"
        n = genome.segments
        jumped = tuple(rng.below(n + 1) for _ in range(n))
        return ArrowbotGenome(jumped, genome.controller), "morphology-jump"
    controller, operator = mutate_controller(genome.controller, rng, params)
    return ArrowbotGenome(genome.morphology, controller), operator


def _move_sensor(genome: ArrowbotGenome, rng: RandomStream) -> ArrowbotGenome:
    n = genome.segments
    m = list(genome.morphology)
    while True:
        pos = rng.below(n)
        inc = rng.below(3) - 1
        old = m[pos]
        new = min(max(old + inc, 0), n)
        m[pos] = new
        if new != old:
            return ArrowbotGenome(tuple(m), genome.controller)


def mutate_controller(
    controller: tuple[int, ...], rng: RandomStream, params: Params
) -> tuple[tuple[int, ...], str]:
    """One controller mutation: insert, delete or "modify", redrawn while impossible.

    ``modify = "zero-to-one"`` [code]: a zero entry becomes +1 (the original's bug);
    ``"flip-sign"`` [text]: a nonzero entry changes sign.
    """
    t_insert: float = params["p_insert"]
    t_delete: float = params["p_insert"] + params["p_delete"]
    flip = params["modify"] == "flip-sign"
    w = list(controller)
    zeros = [i for i, v in enumerate(w) if v == 0]
    has_nonzero = len(zeros) < len(w)
    possible = (
        (zeros and params["p_insert"] > 0)
        or (has_nonzero and params["p_delete"] > 0)
        or ((has_nonzero if flip else zeros) and params["p_modify"] > 0)
    )
    if not possible:
        raise EvaluationError(
            "arrowbot: no controller mutation is possible with these probabilities "
            f"(insert {params['p_insert']}, delete {params['p_delete']}, modify "
            f"{params['p_modify']}) on a controller with {len(w) - len(zeros)} connections"
        )
    rng.random()  # the original tested this draw against a mutation probability of 1.0
    while True:
        r = rng.random()
        if r < t_insert:
            if not zeros:
                continue
            position = zeros[rng.below(len(zeros))]
            sign = (-1, 1)[rng.below(2)]
            w[position] = sign
            return tuple(w), "controller-insert"
        if r < t_delete:
            if not has_nonzero:
                continue
            nonzero = [i for i, v in enumerate(w) if v != 0]
            w[nonzero[rng.below(len(nonzero))]] = 0
            return tuple(w), "controller-delete"
        if flip:
            if not has_nonzero:
                continue
            nonzero = [i for i, v in enumerate(w) if v != 0]
            i = nonzero[rng.below(len(nonzero))]
            w[i] = -w[i]
            return tuple(w), "controller-flip"
        if not zeros:
            continue
        w[zeros[rng.below(len(zeros))]] = 1
        return tuple(w), "controller-modify"
