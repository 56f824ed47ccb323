"""The fleet's controller: a CTRNN, one identical copy per robot (spec: assembly.md "Controller").

Neurons, in the order used throughout: 0-9 sensor, 10 bias (value 1), 11-16 hidden, 17-22 motor.
The 12 parametrised neurons (hidden 0..5, then motor 0..5) each have tau, alpha and an initial
state s0; the bias neuron has no parameters and the sensor neurons none either.

Exact semantics of one control step (``ControllerBatch.step``):

1. The sensor neurons take the values of this step's sensors: raw **[code]**, or their tanh
   **[text]** (``tanh_sensors=True``). The bias neuron is 1.
2. Every hidden and motor neuron i is updated synchronously,
   ``v_i <- tanh(alpha_i * v_i + tau_i * sum_j w_ji * v_j)``, where every v on the right-hand side
   is the value before this update: this step's sensor values, the bias, and the previous step's
   hidden and motor values (s0 before the first step). So a sensor reaches the motors through a
   hidden neuron one step later, and hidden->hidden connections (self-loops too) see last step's
   values.
3. The motor outputs are the six motor neurons' new values, in actuator order: thruster, wheel x,
   wheel y, wheel z, adhesive, tether.

Batching: W controllers (one per world) run on W x 6 robots at once. Each world's connections are
stacked into a dense (23, 12) weight matrix (zero where there is no connection; a repeated
connection adds up). The weighted sum is accumulated source neuron by source neuron with
elementwise numpy operations in a fixed order, never a BLAS product, so that a world's numbers
do not depend on the batch it is in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SENSORS = 10
BIAS = 10
HIDDEN = 6
MOTORS = 6
NEURONS = SENSORS + 1 + HIDDEN + MOTORS  # 23
PARAMETRISED = HIDDEN + MOTORS  # 12: hidden 0..5 then motor 0..5
FIRST_HIDDEN = SENSORS + 1  # neuron 11
FIRST_MOTOR = FIRST_HIDDEN + HIDDEN  # neuron 17


@dataclass(frozen=True)
class Controller:
    """A CTRNN. Neurons: 0-9 sensor, 10 bias (value 1), 11-16 hidden, 17-22 motor.

    Attributes:
        tau: 12 values, hidden 0..5 then motor 0..5.
        alpha: 12 values, same order.
        initial: 12 initial states s0, same order.
        sensor_hidden: (source 0..10 where 10 is the bias, target hidden 0..5, weight).
        hidden_hidden: (source hidden 0..5, target hidden 0..5, weight).
        hidden_motor: (source hidden 0..5 or 6 for the bias, target motor 0..5, weight).
    """

    tau: tuple[float, ...]
    alpha: tuple[float, ...]
    initial: tuple[float, ...]
    sensor_hidden: tuple[tuple[int, int, float], ...]
    hidden_hidden: tuple[tuple[int, int, float], ...]
    hidden_motor: tuple[tuple[int, int, float], ...]

    def __post_init__(self) -> None:
        for name in ("tau", "alpha", "initial"):
            if len(getattr(self, name)) != PARAMETRISED:
                raise ValueError(f"{name} needs {PARAMETRISED} values")
        _check(self.sensor_hidden, SENSORS + 1, HIDDEN, "sensor_hidden")
        _check(self.hidden_hidden, HIDDEN, HIDDEN, "hidden_hidden")
        _check(self.hidden_motor, HIDDEN + 1, MOTORS, "hidden_motor")

    @classmethod
    def empty(cls) -> Controller:
        """No connections, s0 = -1, alpha = 1, tau = 1 (the spec's initial neuron parameters)."""
        return cls(
            tau=(1.0,) * PARAMETRISED,
            alpha=(1.0,) * PARAMETRISED,
            initial=(-1.0,) * PARAMETRISED,
            sensor_hidden=(),
            hidden_hidden=(),
            hidden_motor=(),
        )

    def weights(self) -> np.ndarray:
        """The dense (23, 12) matrix w[source neuron, parametrised target]."""
        w = np.zeros((NEURONS, PARAMETRISED))
        for source, target, weight in self.sensor_hidden:
            w[source, target] += weight  # sources 0..10 are the neuron numbers themselves
        for source, target, weight in self.hidden_hidden:
            w[FIRST_HIDDEN + source, target] += weight
        for source, target, weight in self.hidden_motor:
            neuron = BIAS if source == HIDDEN else FIRST_HIDDEN + source
            w[neuron, HIDDEN + target] += weight
        return w


def _check(
    connections: tuple[tuple[int, int, float], ...], sources: int, targets: int, name: str
) -> None:
    for source, target, _ in connections:
        if not (0 <= source < sources and 0 <= target < targets):
            raise ValueError(f"{name}: connection ({source}, {target}) out of range")


class ControllerBatch:
    """W controllers stepped together on W x 6 robot copies."""

    def __init__(self, controllers: Sequence[Controller], robots: int = 6) -> None:
        count = len(controllers)
        self.weights = np.ascontiguousarray(np.stack([c.weights() for c in controllers]))
        self.tau = np.array([c.tau for c in controllers]).reshape(count, 1, PARAMETRISED)
        self.alpha = np.array([c.alpha for c in controllers]).reshape(count, 1, PARAMETRISED)
        initial = np.array([c.initial for c in controllers], dtype=np.float64)
        self.state = np.ascontiguousarray(
            np.repeat(initial.reshape(count, 1, PARAMETRISED), robots, axis=1)
        )
        # Only source neurons with a connection somewhere in the batch need a multiply-add.
        # Skipping a source whose column is all zero in one world but not another would change
        # that world's sum only by adding exact zeros (x + 0.0 * v == x for finite v), so the
        # result does not depend on the batch.
        self._sources = [j for j in range(NEURONS) if self.weights[:, j, :].any()]
        # (W, 1, 12) weight rows of those sources, sliced once.
        self._rows = [np.ascontiguousarray(self.weights[:, None, j, :]) for j in self._sources]

    def step(self, sensors: np.ndarray, *, tanh_sensors: bool = False) -> np.ndarray:
        """Advance one control step.

        Args:
            sensors: (W, robots, 10) this step's sensor values.
            tanh_sensors: feed tanh of the sensors ([text]) instead of the raw values ([code]).

        Returns:
            (W, robots, 6) the motor neurons' new values.
        """
        inputs = np.tanh(np.ascontiguousarray(sensors)) if tanh_sensors else sensors
        state = self.state
        total = np.zeros_like(state)
        for j, row in zip(self._sources, self._rows, strict=True):
            if j < SENSORS:
                total += inputs[:, :, j : j + 1] * row
            elif j == BIAS:
                total += row  # the bias neuron's value is 1: 1.0 * w == w exactly
            else:
                k = j - FIRST_HIDDEN
                total += state[:, :, k : k + 1] * row
        self.state = np.tanh(np.ascontiguousarray(self.alpha * state + self.tau * total))
        return self.state[:, :, HIDDEN:]
