"""Initial networks and the per-node mutation (spec: grn.md "Mutation", grn-replay.md).

The draw sequence is the 2015 evolution server's in every RNG mode, so replaying an original
run only swaps the random stream.
"""

from __future__ import annotations

from evoplat.families import Params, RandomStream
from evoplat_workers.grn._genome import GrnGenome


def fractions(params: Params) -> tuple[float, float]:
    """(delete threshold dF, insert threshold dI) as the original computed them."""
    change = params["p_density_preserving"]
    delete = (1.0 - change) / (params["insert_delete_ratio"] + 1)
    insert = 1.0 - change - delete
    return delete, delete + insert


def initial(rng: RandomStream, params: Params) -> tuple[GrnGenome, str]:
    """``random``: every weight uniform in {-1, 0, 1}; ``sparse``: those draws are made and
    thrown away (as the original did), then the empty network gets one mutation."""
    n: int = params["size"]
    dense = [rng.below(3) - 1 for _ in range(n * n)]
    if params["initial"] == "random":
        return GrnGenome.of(dense), "init-random"
    sparse, _ = mutate(GrnGenome(bytes(n * n)), rng, params)
    return sparse, "init-sparse"


def mutate(genome: GrnGenome, rng: RandomStream, params: Params) -> tuple[GrnGenome, str]:
    """Each node is picked with probability ``node_probability`` and, if picked, gets one
    operation on its column [code] (its influence on the others) or row [text] (its inputs).
    A mutation that picks no node still makes a new genome [code]."""
    n = genome.size
    v = bytearray(genome.cells)  # signed weights as bytes: 0, 1, and 255 for -1
    picked = 0
    mu: float = params["node_probability"]
    for node in range(n):
        if rng.random() < mu:
            _mutate_node(v, node, n, rng, params)
            picked += 1
    return GrnGenome(bytes(v)), ("node-mutation" if picked else "no-change")


def _mutate_node(v: bytearray, node: int, n: int, rng: RandomStream, params: Params) -> None:
    if params["mutation_axis"] == "column":
        slots = [k * n + node for k in range(n)]
    else:
        slots = [node * n + k for k in range(n)]
    regulators = sum(1 for s in slots if v[s])
    d_f, d_i = fractions(params)
    r = rng.random()
    if params["impossible"] == "fall-through":
        # [code]: an impossible delete inserts, an impossible insert is density-preserving.
        if r < d_f and regulators != 0:
            _delete(v, slots, regulators, rng)
        elif r < d_i and regulators != n:
            _insert(v, slots, regulators, rng)
        else:
            if regulators != 0:
                _delete(v, slots, regulators, rng)
                regulators -= 1
            _insert(v, slots, regulators, rng)
        return
    # [text]: an impossible operation leaves the node unchanged.
    if r < d_f:
        if regulators != 0:
            _delete(v, slots, regulators, rng)
    elif r < d_i:
        if regulators != n:
            _insert(v, slots, regulators, rng)
    else:
        if regulators != 0:
            _delete(v, slots, regulators, rng)
            regulators -= 1
        if regulators != n:
            _insert(v, slots, regulators, rng)


def _delete(v: bytearray, slots: list[int], regulators: int, rng: RandomStream) -> None:
    pos = rng.below(regulators)
    nonzero = [s for s in slots if v[s]]
    v[nonzero[pos]] = 0


def _insert(v: bytearray, slots: list[int], regulators: int, rng: RandomStream) -> None:
    pos = rng.below(len(slots) - regulators)
    zeros = [s for s in slots if not v[s]]
    v[zeros[pos]] = _MINUS_ONE if rng.random() < 0.5 else 1


_MINUS_ONE = 0xFF  # -1 as a signed byte
