"""Actuator laws (spec: assembly.md "Actuators"), vectorised across worlds; no PyBullet here.

Motor order per robot: thruster, wheel x, wheel y, wheel z, adhesive, tether.
"""

from __future__ import annotations

import numpy as np

THRUST_THRESHOLD = -0.8
FUEL_BUDGET = 10.0
WHEEL_TORQUE = 0.1
WHEEL_BUDGET = 0.05
TETHER_GAIN = 50.0
TETHER_DAMPING = 10.0


def thrust(motor: np.ndarray, used: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Thruster force magnitude and the fuel used afterwards.

    No thrust if m < -0.8, else (m + 0.8) / 1.8; used += dt |F|, and no thrust in a step whose
    impulse would take ``used`` above the budget 10 (reaching it exactly is allowed).
    """
    force = np.where(motor < THRUST_THRESHOLD, 0.0, (motor - THRUST_THRESHOLD) / 1.8)
    after = used + dt * force
    fire = (force > 0) & (after <= FUEL_BUDGET)
    return np.where(fire, force, 0.0), np.where(fire, after, used)


def wheels(motors: np.ndarray, momentum: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame wheel torques 0.1 m per axis and the accumulated angular impulse afterwards.

    A torque whose impulse would take that axis's accumulated impulse outside +-0.05 is not
    applied that step; a torque of the other sign unwinds it.
    """
    torque = WHEEL_TORQUE * motors
    after = momentum + dt * torque
    ok = np.abs(after) <= WHEEL_BUDGET
    return np.where(ok, torque, 0.0), np.where(ok, after, momentum)


def tether_tension(
    out_a: np.ndarray, out_b: np.ndarray, length: np.ndarray, previous: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Tension T = max(0, 50 min(m_a, m_b) + 10 (l - l_prev) / l_prev) and whether it is on.

    The tether is on when both robots' tether outputs are > 0; off, the tension is 0.
    """
    on = (out_a > 0) & (out_b > 0)
    pull = TETHER_GAIN * np.minimum(out_a, out_b) + TETHER_DAMPING * (length - previous) / previous
    return np.where(on, np.maximum(pull, 0.0), 0.0), on
