"""Assembly evaluations per second per core: one world per call against batched worlds.

The controllers are random dense CTRNNs (they thrust, spin, weld and tether), simulated for the
full 1040 steps with the default options. One process, so the rates are per core: ``wall`` is
evaluations per second of elapsed time, ``cpu`` per second of this process's CPU time (steadier
when other work shares the machine). The baseline is the same controllers simulated one world
per call in this process; the anchor is the original's ~7 evaluations/s/core (0.14 s per
evaluation, ODE in C++), which batched evaluation must reach. ``physics only`` is the floor set by
PyBullet alone: building the worlds, stepping them and reading every body's state each step.

Run: .venv/bin/python benchmarks/assembly_eval.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as pb

from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._simulate import simulate_batch
from evoplat_workers.assembly._world import build, clients

ANCHOR = 7.0
BATCH = 8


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


def rate(controllers: list[Controller], batch: int, options: SimOptions) -> tuple[float, float]:
    """(wall, cpu) evaluations per second, ``batch`` worlds per call."""
    wall, cpu = time.perf_counter(), time.process_time()
    for i in range(0, len(controllers), batch):
        simulate_batch(controllers[i : i + batch], options)
    n = len(controllers)
    return n / (time.perf_counter() - wall), n / (time.process_time() - cpu)


def _evaluate_share(seeds: list[int]) -> int:
    """In a worker process: simulate these controllers, BATCH worlds per call."""
    controllers = [random_controller(s) for s in seeds]
    options = SimOptions()
    simulate_batch(controllers[:1], SimOptions(steps=2))  # its own warm clients
    for i in range(0, len(controllers), BATCH):
        simulate_batch(controllers[i : i + BATCH], options)
    return len(controllers)


def two_processes(count: int) -> float:
    """Evaluations per second per core with 2 worker processes, each batched (wall time,
    the processes started and warmed before the clock starts)."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_evaluate_share, [[0], [1]])  # start and warm both
        wall = time.perf_counter()
        done = sum(pool.map(_evaluate_share, [list(range(0, count, 2)), list(range(1, count, 2))]))
        return done / (time.perf_counter() - wall) / 2


def physics_only(count: int, options: SimOptions) -> tuple[float, float]:
    """(wall, cpu) 'evaluations' per second of PyBullet alone, ``count`` worlds."""
    ids = clients(count)
    wall, cpu = time.perf_counter(), time.process_time()
    for client in ids:
        build(client, options)
    for _ in range(options.steps):
        for client in ids:
            for body in range(8):
                pb.getBasePositionAndOrientation(body, physicsClientId=client)
            pb.stepSimulation(physicsClientId=client)
    return count / (time.perf_counter() - wall), count / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    count = BATCH if args.quick else 3 * BATCH
    controllers = [random_controller(s) for s in range(count)]
    options = SimOptions()
    simulate_batch(controllers, SimOptions(steps=2))  # warm the client pool
    single = rate(controllers, 1, options)
    rows = [("1 (baseline)", single)]
    rows.append((str(BATCH), rate(controllers, BATCH, options)))
    if count > BATCH:
        rows.append((str(count), rate(controllers, count, options)))
    rows.append((f"{BATCH}, physics only", physics_only(BATCH, options)))
    print(f"{count} evaluations per row, {options.steps} steps each")
    head = (
        "worlds/call",
        "wall evals/s",
        "vs baseline",
        "vs anchor 7/s",
        "cpu evals/s",
        "vs anchor",
    )
    print(f"{head[0]:>18} {head[1]:>13} {head[2]:>12} {head[3]:>14} {head[4]:>12} {head[5]:>10}")
    for name, (wall, cpu) in rows:
        print(
            f"{name:>18} {wall:>13.2f} {wall / single[0]:>11.2f}x {wall / ANCHOR:>13.2f}x"
            f" {cpu:>12.2f} {cpu / ANCHOR:>9.2f}x"
        )
    per_core = two_processes(2 * count)
    print(
        f"{'2 processes x ' + str(BATCH):>18} {per_core:>13.2f} {per_core / single[0]:>11.2f}x"
        f" {per_core / ANCHOR:>13.2f}x   (per core: {2 * count} evaluations over 2 processes)"
    )


if __name__ == "__main__":
    main()
