"""The fitness components' formulas, in one place: the simulator's final values and the replay
page's running values over time are computed by these same functions, so the replay cannot
silently disagree with the recorded metrics.

Each works on arrays of any shape (runs, steps, robots), element by element.
"""

from __future__ import annotations

import numpy as np

from evoplat_workers.assembly._actuators import FUEL_BUDGET

__all__ = [
    "EP_START",
    "PAIR_OF_ROBOT",
    "V_LIMIT",
    "coherence",
    "fuel_left",
    "positioning",
    "robot_sum",
    "speed_gate",
]

EP_START = 375.0
"""E_p at the start (the parts' light sources as placed): the "final" F_P counts from it."""

V_LIMIT = 10.0
"""F_P and F_C are zero once two parts' surfaces have moved apart this fast (the gate)."""

PAIR_OF_ROBOT = (0, 0, 1, 1, 2, 2)
"""The pair (and light colour) of each robot."""


def positioning(
    ep_first: np.ndarray, ep_now: np.ndarray, ep_best: np.ndarray, form: str
) -> np.ndarray:
    """F_P before the speed gate: ``"final"`` max(0, 375 - E_p(now)) [code], ``"best"``
    E_p(0) - min E_p so far [text]."""
    if form == "final":
        out: np.ndarray = np.maximum(0.0, EP_START - ep_now)
    else:
        out = ep_first - ep_best
    return out


def speed_gate(v_max: np.ndarray) -> np.ndarray:
    """Where the fastest surface speed between the parts so far is below :data:`V_LIMIT`."""
    gate: np.ndarray = v_max < V_LIMIT
    return gate


def coherence(v_max: np.ndarray) -> np.ndarray:
    """F_C: (V_LIMIT - v_max) / V_LIMIT under the gate, 0 above it."""
    out: np.ndarray = np.where(speed_gate(v_max), (V_LIMIT - v_max) / V_LIMIT, 0.0)
    return out


def fuel_left(used: np.ndarray, form: str) -> np.ndarray:
    """Each robot's F_F term: ``"code"`` 2 - 2 used / budget, ``"text"`` 1 - used / budget."""
    out: np.ndarray = 2.0 - 2.0 * used / FUEL_BUDGET if form == "code" else 1.0 - used / FUEL_BUDGET
    return out


def robot_sum(values: np.ndarray) -> np.ndarray:
    """Sum over the robots (the last axis of a (worlds, robots) array), left to right,
    whatever the batch (numpy may reorder a reduction, and results must not depend on it)."""
    total = values[:, 0].copy()
    for r in range(1, values.shape[1]):
        total = total + values[:, r]
    return total
