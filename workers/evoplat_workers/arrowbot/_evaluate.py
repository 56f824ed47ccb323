"""The batched Arrowbot evaluator (spec: arrowbot.md "Simulation and error", replay §4).

All genomes of a batch and all N target runs of each genome are integrated together: the state
is one (rows, N) array with a row per (genome, target). Every arithmetic step is an elementwise
numpy operation in exactly the original binary's order (sequential sums, no fused multiply-add,
the compiled RK4 combination), so a genome's result is the same to the last bit whatever batch
it is in; the logarithms use the C library's log10 (Python's ``math.log10``) for the same reason.

Divergence guard [code]: right-hand-side calls are counted per run; on every 40th call, if any
component of the state passed to that call has magnitude >= 100, the right-hand side is zero from
that call on (the state freezes). Frozen rows leave the working set, which makes unstable
controllers cheap.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from evoplat.families import Params
from evoplat_workers.arrowbot._genome import ArrowbotGenome

GUARD_INTERVAL = 40
"""The divergence guard looks at every 40th right-hand-side call."""

GUARD_LIMIT = 100.0
"""A state component of at least this magnitude at a guarded call freezes the run."""

WORKING_SET = 400_000
"""Doubles the integration's arrays may hold at once (about 3 MB; N (N + 10) per run): larger
batches are integrated in chunks, because arrays that fall out of the cache cost more than the
extra numpy calls."""


def evaluate_batch(genomes: Sequence[ArrowbotGenome], params: Params) -> dict[str, np.ndarray]:
    """Evaluate genomes: ``error`` (log10 pointing error) and ``connections`` per genome."""
    n: int = params["segments"]
    count = len(genomes)
    if count == 0:
        return {"error": np.zeros(0), "connections": np.zeros(0)}
    morphology = np.array([g.morphology for g in genomes], dtype=np.int64).reshape(count, n)
    controller = np.array([g.controller for g in genomes], dtype=np.int64).reshape(count, 2 * n * n)
    per_chunk = max(1, WORKING_SET // (n * n * (n + 10)))
    final = np.concatenate(
        [
            integrate(
                morphology[start : start + per_chunk],
                controller[start : start + per_chunk],
                n,
                dt=params["dt"],
                steps=steps_for(params),
                guard=params["divergence_guard"],
            )
            for start in range(0, count, per_chunk)
        ]
    )
    squared = pointing_errors(final, n).reshape(count, n)
    if params["error_form"] == "mean-log":
        logs = np.array([_log10(v) for v in squared.ravel().tolist()]).reshape(count, n)
        # The original summed the evaluations v_k = -log10 E_k from 0, ((0 + v_0) + v_1) + ...,
        # and its error is -(sum / N). Negation is exact, so only the sign of a zero result
        # depends on this order: with every E_k = 1 the original's evaluation is +0.0.
        evaluation = np.zeros(count)
        for k in range(n):
            evaluation += -logs[:, k]
        evaluation /= n
        error = -evaluation
    else:
        mean = squared[:, 0].copy()
        for k in range(1, n):
            mean += squared[:, k]
        mean /= n
        error = np.array([_log10(v) for v in mean.tolist()])
    connections = np.count_nonzero(controller, axis=1).astype(np.float64)
    return {"error": error, "connections": connections}


def steps_for(params: Params) -> int:
    """The number of RK4 steps: the time span divided by the step, rounded."""
    steps: int = round(params["time_span"] / params["dt"])
    return max(1, steps)


def system_matrices(
    morphology: np.ndarray, controller: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(W, Phi)`` with ``dr/dt = W T + Phi r`` and ``Phi = Y - W J K`` (exact integers)."""
    count = morphology.shape[0]
    w = controller[:, : n * n].reshape(count, n, n)
    y = controller[:, n * n :].reshape(count, n, n)
    # J[b, sensor, segment] = 1 when the sensor sits on that segment (segments counted from 1).
    j = (morphology[:, :, None] == np.arange(1, n + 1)[None, None, :]).astype(np.int64)
    k = np.tril(np.ones((n, n), dtype=np.int64))
    phi = y - (w @ j) @ k
    return w, phi


def integrate(
    morphology: np.ndarray,
    controller: np.ndarray,
    n: int,
    *,
    dt: float,
    steps: int,
    guard: bool,
) -> np.ndarray:
    """Integrate every (genome, target) run from r(0) = 0; returns the final states.

    Row ``b * n + k`` of the result is genome b's run towards target ``e_k``. Internally the
    state is component-major, (n, rows), so that every operation reads contiguous memory.
    """
    count = morphology.shape[0]
    w, phi = system_matrices(morphology, controller, n)
    rows = count * n
    # psi[i, b*n + k] = W[b, i, k]: the run towards e_k is driven by column k of W.
    psi = np.ascontiguousarray(w.transpose(1, 0, 2).reshape(n, rows), dtype=np.float64)
    # cols[j][i, b*n + k] = Phi[b, i, j], the coefficient of x_j in component i.
    phi_rows = np.repeat(phi.astype(np.float64), n, axis=0)
    cols = [np.ascontiguousarray(phi_rows[:, :, j].T) for j in range(n)]

    half, b6, b3 = dt / 2, dt / 6, dt / 3
    x = np.zeros((n, rows))
    result = np.empty((n, rows))
    index = np.arange(rows)  # which original row each working column is
    k1, k2, k3, k4, stage, tmp = (np.empty((n, rows)) for _ in range(6))

    def rhs(state: np.ndarray, out: np.ndarray) -> None:
        # ((psi_i + phi_i0 x_0) + phi_i1 x_1) + ... in this order, for bit-exact sums.
        np.multiply(cols[0], state[0], out=tmp)
        np.add(psi, tmp, out=out)
        for jj in range(1, n):
            np.multiply(cols[jj], state[jj], out=tmp)
            np.add(out, tmp, out=out)

    call = 0
    for _ in range(steps):
        if x.shape[1] == 0:
            break
        rhs(x, k1)
        np.multiply(k1, half, out=stage)
        np.add(x, stage, out=stage)
        rhs(stage, k2)
        np.multiply(k2, half, out=stage)
        np.add(x, stage, out=stage)
        rhs(stage, k3)
        np.multiply(k3, dt, out=stage)
        np.add(x, stage, out=stage)
        call += 4
        frozen = None
        if guard and call % GUARD_INTERVAL == 0:
            hit = np.abs(stage).max(axis=0) >= GUARD_LIMIT
            if hit.any():
                frozen = hit
        rhs(stage, k4)
        if frozen is not None:
            k4[:, frozen] = 0.0
        # x <- ((b6 k1 + b3 k2) + (b3 k3 + b6 k4)) + x, the compiled original's order.
        np.multiply(k1, b6, out=k1)
        np.multiply(k2, b3, out=k2)
        np.add(k1, k2, out=k1)
        np.multiply(k3, b3, out=k3)
        np.multiply(k4, b6, out=k4)
        np.add(k3, k4, out=k3)
        np.add(k1, k3, out=k1)
        np.add(k1, x, out=x)
        if frozen is not None:
            result[:, index[frozen]] = x[:, frozen]
            keep = ~frozen
            x, psi, index = x[:, keep], psi[:, keep], index[keep]
            cols = [c[:, keep] for c in cols]
            live = x.shape[1]
            k1, k2, k3, k4, stage, tmp = (np.empty((n, live)) for _ in range(6))
    result[:, index] = x
    return np.ascontiguousarray(result.T)


def pointing_errors(final: np.ndarray, n: int) -> np.ndarray:
    """E_k per run: ``acc = 0; s = 0; for i: s += x_i; acc += (T_i - s)^2``, T = e_k."""
    rows = final.shape[0]
    target = np.arange(rows) % n
    acc = np.zeros(rows)
    s = np.zeros(rows)
    for i in range(n):
        s += final[:, i]
        d = (target == i).astype(np.float64) - s
        acc += d * d
    return acc


def _log10(value: float) -> float:
    if value > 0.0:
        return math.log10(value)
    if value == 0.0:
        return -math.inf
    return math.nan


def summarize(front: Sequence[ArrowbotGenome], params: Any) -> dict[str, float]:
    """μ over the front, both forms: ``mu_l1`` [code] and ``mu_hamming`` [text].

    ``mu_l1``: the L1 distance between the first three sensors' attachments and (1, 2, 3) (the
    original analysis used three sensors for every N; for N < 3 the first N). ``mu_hamming``:
    the number of sensors not on their own segment (Hamming distance to J = I).
    """
    if not front:
        return {"mu_l1": math.nan, "mu_hamming": math.nan}
    l1 = min(sum(abs(m - (i + 1)) for i, m in enumerate(g.morphology[:3])) for g in front)
    ham = min(sum(1 for i, m in enumerate(g.morphology) if m != i + 1) for g in front)
    return {"mu_l1": float(l1), "mu_hamming": float(ham)}
