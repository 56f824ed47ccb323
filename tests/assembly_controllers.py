"""Assembly controllers the tests share."""

from __future__ import annotations

import numpy as np

from evoplat_workers.assembly._ctrnn import Controller


def random_controller(seed: int) -> Controller:
    """A dense random controller: it thrusts, spins, welds and tethers."""
    rng = np.random.default_rng(seed)

    def conns(sources: int, targets: int, n: int) -> tuple[tuple[int, int, float], ...]:
        return tuple(
            (int(rng.integers(sources)), int(rng.integers(targets)), float(rng.uniform(-3, 3)))
            for _ in range(n)
        )

    return Controller(
        tau=tuple(float(x) for x in rng.uniform(0.5, 2, 12)),
        alpha=tuple(float(x) for x in rng.uniform(-1, 1, 12)),
        initial=(-1.0,) * 12,
        sensor_hidden=conns(11, 6, 20),
        hidden_hidden=conns(6, 6, 10),
        hidden_motor=conns(7, 6, 15),
    )
