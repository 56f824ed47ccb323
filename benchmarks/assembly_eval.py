"""Assembly evaluations per second per core: one world per call against batched worlds.

The controllers are random dense CTRNNs (they thrust, spin, weld and tether), simulated for the
full 1040 steps with the default options. The anchor is the original's ~7 evaluations/s/core
(0.14 s per evaluation, ODE in C++). One process, so the numbers are per core.

Run: .venv/bin/python benchmarks/assembly_eval.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._simulate import simulate_batch

ANCHOR = 7.0


def random_controller(seed: int) -> Controller:
    rng = np.random.default_rng(seed)

    def conns(sources: int, targets: int, n: int) -> tuple[tuple[int, int, float], ...]:
        return tuple(
            (int(rng.integers(sources)), int(rng.integers(targets)), float(rng.uniform(-3, 3)))
            for _ in range(n)
        )

    return Controller(
        tau=(1.0,) * 12,
        alpha=(1.0,) * 12,
        initial=(-1.0,) * 12,
        sensor_hidden=conns(11, 6, 12),
        hidden_hidden=conns(6, 6, 6),
        hidden_motor=conns(7, 6, 10),
    )


def rate(controllers: list[Controller], batch: int, options: SimOptions) -> float:
    start = time.perf_counter()
    for i in range(0, len(controllers), batch):
        simulate_batch(controllers[i : i + batch], options)
    return len(controllers) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    count = 8 if args.quick else 24
    controllers = [random_controller(s) for s in range(count)]
    options = SimOptions()
    simulate_batch(controllers[:1], options)  # warm the client pool
    single = rate(controllers, 1, options)
    print(f"{'worlds/call':>11} {'evals/s/core':>13} {'vs single':>10} {'vs anchor 7/s':>14}")
    print(f"{1:>11} {single:>13.2f} {1.0:>9.2f}x {single / ANCHOR:>13.2f}x")
    for batch in (8,):
        batched = rate(controllers, batch, options)
        print(f"{batch:>11} {batched:>13.2f} {batched / single:>9.2f}x {batched / ANCHOR:>13.2f}x")


if __name__ == "__main__":
    main()
