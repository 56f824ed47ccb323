"""Batched simulation of the assembly task and its fitness components (spec: assembly.md).

W controllers are simulated together, one PyBullet DIRECT client per world (every world at the
origin), the clients kept warm in a per-process pool (``_world.clients``); each evaluation resets
its client and rebuilds the world, so what ran before in a client cannot matter. Sensors, the
CTRNN and the actuator laws are numpy operations across all worlds; only reading the state,
applying forces, welds and stepping are per-world PyBullet calls.

Per control step: read the state -> sensors -> CTRNN -> actuators (thrust, wheels, tether forces,
welds made or destroyed) -> read the velocities -> step (``substeps`` physics steps) -> collect
the contacts (the collision speed uses the velocities read before the step; the contact list
also serves the [text] adhesion test of the next step).

Choices this module makes where the spec is silent:
- Sensors are read at the start of each of the 1040 steps; F_L and F_X average those 1040
  readings. E_p(t) is taken at the start of every step and once after the last one (1041
  values); E_p(final) is the last of them.
- The tether's l_prev is the pair's centre distance at the previous step whether or not the
  tether was on (at the first step l_prev = l). A robot can be welded to both parts.
- The thruster force is applied along +d at the robot's centre; the [text] body axis is the body
  -x axis, which points towards the parts (+y in the world) at the start.
- The collision gate applies to both forms of F_P.

[code]/[text] options (``SimOptions``; [code] is the default of each):
- ``positioning_error``: "squared" E_p = sum_k |L_k(1) - L_k(2)|^2 [code] (E_p(0) = 375) |
  "distance" plain distances [text].
- ``light_output``: "code" ln(l/l0) + 1 with 1/d^2 replaced by 1/0.2 when d^2 <= 0.2 |
  "text" ln(l/l0) with 1/d^2 saturated at 1/R^2 when d <= R = 0.2.
- ``tanh_sensors``: False, sensors fed raw to the CTRNN [code] | True, tanh of them [text].
- ``thruster_direction``: "start-position", the body-frame direction normalise(0, y, z - 0.25)
  of the robot's start position [code] | "body-axis", the body -x axis [text].
- ``adhesion_test``: "aabb" bounding-box overlap (getAABB), which fires before contact [code] |
  "contact" a contact point in the previous step [text].
- ``tether_sensor_holds``: True, the tension sensor keeps its last value while the tether is off
  [code] | False, it reads 0 [text-like alternative; the spec marks only the [code] behaviour].
- ``sensor_spheres``: True, robots see each other's sensor spheres (within centre distance 2.0)
  [code] | False, only the robot bodies.
- ``f_p``: "final" max(0, 375 - E_p(final)) [code] | "best" E_p(0) - min_t E_p(t) [text].
- ``f_l``: "code" sum_robots mean_t max(L + 2, 0) | "text" sum_robots mean_t L.
- ``f_x``: "code" sum_robots mean_t (1 - depth) | "text" sum_robots mean_t depth.
- ``f_f``: "code" sum_robots (2 - 2 used/10) | "text" sum_robots (1 - used/10).
Not [code]/[text] but options too: ``steps`` (1040), ``dt`` (0.05), ``substeps`` (2), ``ccd``
(continuous collision detection for the robots, on).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pybullet as pb

from evoplat_workers.assembly._actuators import FUEL_BUDGET, WHEEL_BUDGET, tether_tension
from evoplat_workers.assembly._actuators import thrust as thrust_law
from evoplat_workers.assembly._actuators import wheels as wheel_law
from evoplat_workers.assembly._ctrnn import Controller, ControllerBatch
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._sensors import (
    light_output,
    light_positions,
    luminosity,
    positioning_error,
    proximity,
)
from evoplat_workers.assembly._world import (
    PART_IDS,
    PARTS,
    ROBOT_COLOURS,
    ROBOT_IDS,
    ROBOT_POSITIONS,
    ROBOTS,
    build,
    clients,
    light_offsets,
    rotate,
    rotation_matrices,
)

__all__ = ["COMPONENTS", "SimOptions", "simulate_batch", "simulate_trace"]

COMPONENTS = (
    "f_p",
    "f_p_ungated",
    "f_l",
    "f_x",
    "f_a",
    "f_f",
    "f_c",
    "v_max",
    "ep_final",
    "ep_min",
)
V_LIMIT = 10.0
EP_START = 375.0
WELD_FORCE = 1e9
_A = np.array([0, 2, 4])
_B = np.array([1, 3, 5])
_PAIR_OF_ROBOT = np.array([0, 0, 1, 1, 2, 2])
_BODIES = (*PART_IDS, *ROBOT_IDS)


def thruster_directions(kind: str) -> np.ndarray:
    """(6, 3) unit thrust directions in the robots' body frames."""
    if kind == "body-axis":
        return np.tile([-1.0, 0.0, 0.0], (ROBOTS, 1))
    raw = np.column_stack([np.zeros(ROBOTS), ROBOT_POSITIONS[:, 1], ROBOT_POSITIONS[:, 2] - 0.25])
    unit: np.ndarray = raw / np.sqrt(np.sum(raw * raw, axis=1))[:, None]
    return unit


def simulate_batch(controllers: Sequence[Controller], options: SimOptions) -> dict[str, np.ndarray]:
    """Simulate each controller's fleet once; one float64 array per component (COMPONENTS)."""
    if not controllers:
        return {name: np.zeros(0) for name in COMPONENTS}
    return _simulate(controllers, options, None)


def simulate_trace(controller: Controller, options: SimOptions) -> dict[str, np.ndarray]:
    """One simulation with per-step arrays for a replay, plus the final components.

    Keys: ``part_position`` (T+1, 2, 3), ``part_orientation`` (T+1, 2, 4) quaternions xyzw,
    ``robot_position`` (T+1, 6, 3), ``robot_orientation`` (T+1, 6, 4), ``ep`` (T+1,),
    ``tether_on`` (T, 3), ``welded`` (T, 6, 2) (after the step's adhesion), ``fuel_used`` (T, 6),
    ``v_max`` (T,) running maximum, ``f_l`` and ``f_x`` (T,) running values of those components,
    and every component of ``simulate_batch`` as a 0-d array.
    """
    trace: dict[str, list[Any]] = {}
    result = _simulate([controller], options, trace)
    out = {k: np.asarray(v) for k, v in trace.items()}
    out.update({k: np.asarray(v[0]) for k, v in result.items()})
    return out


def _read_state(ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    pos = np.empty((len(ids), len(_BODIES), 3))
    orn = np.empty((len(ids), len(_BODIES), 4))
    for w, client in enumerate(ids):
        for b in _BODIES:
            p, q = pb.getBasePositionAndOrientation(b, physicsClientId=client)
            pos[w, b] = p
            orn[w, b] = q
    return pos, orn


def _overlap(a: tuple[Any, Any], b: tuple[Any, Any]) -> bool:
    return all(a[0][i] <= b[1][i] and b[0][i] <= a[1][i] for i in range(3))


def _simulate(
    controllers: Sequence[Controller], options: SimOptions, trace: dict[str, list[Any]] | None
) -> dict[str, np.ndarray]:
    count = len(controllers)
    steps, dt = options.steps, options.dt
    ids = clients(count)
    for client in ids:
        build(client, options)
    net = ControllerBatch(controllers, ROBOTS)
    offsets = light_offsets()
    directions = thruster_directions(options.thruster_direction)
    text_light = options.light_output == "text"
    used = np.zeros((count, ROBOTS))
    wheel = np.zeros((count, ROBOTS, 3))
    tension = np.zeros((count, 3))
    welds: list[dict[tuple[int, int], int]] = [{} for _ in range(count)]
    ever = np.zeros((count, ROBOTS), dtype=bool)
    v_max = [0.0] * count
    touching: list[set[tuple[int, int]]] = [set() for _ in range(count)]
    light_sum = np.zeros((count, ROBOTS))
    prox_sum = np.zeros((count, ROBOTS))
    ep = np.zeros((count, steps + 1))
    l0: np.ndarray | None = None
    length_prev: np.ndarray | None = None
    for t in range(steps + 1):
        pos, orn = _read_state(ids)
        part_pos, part_rot = pos[:, :PARTS], rotation_matrices(orn[:, :PARTS])
        robot_pos, robot_rot = pos[:, PARTS:], rotation_matrices(orn[:, PARTS:])
        lights = light_positions(part_pos, part_rot, offsets)
        ep[:, t] = positioning_error(lights, squared=options.positioning_error == "squared")
        if trace is not None:
            _record(trace, pos, orn, ep[0, t])
        if t == steps:
            break
        prox = proximity(
            part_pos, part_rot, robot_pos, robot_rot, sensor_spheres=options.sensor_spheres
        )
        lum = luminosity(lights, robot_pos, ROBOT_COLOURS, text=text_light)
        if l0 is None:
            l0 = lum.copy()
        light = light_output(lum, l0, text=text_light)
        sensors = np.empty((count, ROBOTS, 10))
        sensors[..., 0:3] = prox
        sensors[..., 3] = light
        for w in range(count):
            for r in range(ROBOTS):
                sensors[w, r, 4] = sum(1 for key in welds[w] if key[0] == r)
        sensors[..., 5:8] = wheel / WHEEL_BUDGET
        sensors[..., 8] = 1.0 - 2.0 * used / FUEL_BUDGET
        sensors[..., 9] = tension[:, _PAIR_OF_ROBOT] / 50.0
        light_sum += light if options.f_l == "text" else np.maximum(light + 2.0, 0.0)
        prox_sum += prox[..., 0] if options.f_x == "text" else 1.0 - prox[..., 0]

        motors = net.step(sensors, tanh_sensors=options.tanh_sensors)
        force, used = thrust_law(np.ascontiguousarray(motors[..., 0]), used, dt)
        torque, wheel = wheel_law(np.ascontiguousarray(motors[..., 1:4]), wheel, dt)
        diff = robot_pos[:, _B] - robot_pos[:, _A]
        length = np.sqrt(np.sum(diff * diff, axis=-1))
        if length_prev is None:
            length_prev = length
        pull, on = tether_tension(motors[:, _A, 5], motors[:, _B, 5], length, length_prev)
        length_prev = length
        tension = np.where(on, pull, tension) if options.tether_sensor_holds else pull
        forces = force[..., None] * rotate(robot_rot, np.broadcast_to(directions, robot_pos.shape))
        unit = diff / length[..., None]
        forces[:, _A] += pull[..., None] * unit
        forces[:, _B] -= pull[..., None] * unit
        torques = rotate(robot_rot, torque)
        adhesive = motors[..., 4] > 0

        for w, client in enumerate(ids):
            for r in range(ROBOTS):
                body = ROBOT_IDS[r]
                if force[w, r] != 0 or (on[w, _PAIR_OF_ROBOT[r]] and pull[w, _PAIR_OF_ROBOT[r]]):
                    pb.applyExternalForce(
                        body,
                        -1,
                        forces[w, r].tolist(),
                        robot_pos[w, r].tolist(),
                        pb.WORLD_FRAME,
                        physicsClientId=client,
                    )
                if torque[w, r].any():
                    pb.applyExternalTorque(
                        body, -1, torques[w, r].tolist(), pb.WORLD_FRAME, physicsClientId=client
                    )
            _adhesion(client, welds[w], adhesive[w], pos[w], orn[w], touching[w], options)
            for key in welds[w]:
                ever[w, key[0]] = True
            velocity = [pb.getBaseVelocity(b, physicsClientId=client)[0] for b in _BODIES]
            pb.stepSimulation(physicsClientId=client)
            touching[w] = set()
            for contact in pb.getContactPoints(physicsClientId=client):
                a, b = sorted((contact[1], contact[2]))
                if (a, b) in touching[w]:
                    continue
                touching[w].add((a, b))
                if a < PARTS <= b and (b - PARTS, a) in welds[w]:
                    continue
                va, vb = velocity[a], velocity[b]
                speed = math.sqrt(sum((va[i] - vb[i]) ** 2 for i in range(3)))
                v_max[w] = max(v_max[w], speed)
        if trace is not None:
            trace.setdefault("tether_on", []).append(on[0].copy())
            welded = np.zeros((ROBOTS, PARTS), dtype=bool)
            for r, p in welds[0]:
                welded[r, p] = True
            trace.setdefault("welded", []).append(welded)
            trace.setdefault("fuel_used", []).append(used[0].copy())
            trace.setdefault("v_max", []).append(v_max[0])
            trace.setdefault("f_l", []).append(_robot_sum(light_sum / (t + 1))[0])
            trace.setdefault("f_x", []).append(_robot_sum(prox_sum / (t + 1))[0])

    v = np.array(v_max)
    if options.f_p == "final":
        ungated = np.maximum(0.0, EP_START - ep[:, -1])
    else:
        ungated = ep[:, 0] - ep.min(axis=1)
    fuel = 2.0 - 2.0 * used / FUEL_BUDGET if options.f_f == "code" else 1.0 - used / FUEL_BUDGET
    return {
        "f_p": np.where(v < V_LIMIT, ungated, 0.0),
        "f_p_ungated": ungated,
        "f_l": _robot_sum(light_sum / steps),
        "f_x": _robot_sum(prox_sum / steps),
        "f_a": ever.sum(axis=1).astype(np.float64),
        "f_f": _robot_sum(fuel),
        "f_c": np.where(v < V_LIMIT, (V_LIMIT - v) / V_LIMIT, 0.0),
        "v_max": v,
        "ep_final": ep[:, -1].copy(),
        "ep_min": ep.min(axis=1),
    }


def _robot_sum(values: np.ndarray) -> np.ndarray:
    """Sum over robots, left to right, whatever the batch (numpy may reorder a reduction)."""
    total = values[:, 0].copy()
    for r in range(1, ROBOTS):
        total = total + values[:, r]
    return total


def _record(trace: dict[str, list[Any]], pos: np.ndarray, orn: np.ndarray, ep: float) -> None:
    trace.setdefault("part_position", []).append(pos[0, :PARTS].copy())
    trace.setdefault("part_orientation", []).append(orn[0, :PARTS].copy())
    trace.setdefault("robot_position", []).append(pos[0, PARTS:].copy())
    trace.setdefault("robot_orientation", []).append(orn[0, PARTS:].copy())
    trace.setdefault("ep", []).append(ep)


def _adhesion(
    client: int,
    welds: dict[tuple[int, int], int],
    adhesive: np.ndarray,
    pos: np.ndarray,
    orn: np.ndarray,
    touching: set[tuple[int, int]],
    options: SimOptions,
) -> None:
    """Make the welds of robots whose adhesive is on and destroy those of robots whose is off."""
    boxes: dict[int, Any] = {}
    for r in range(ROBOTS):
        robot = ROBOT_IDS[r]
        if not adhesive[r]:
            for p in PART_IDS:
                cid = welds.pop((r, p), None)
                if cid is not None:
                    pb.removeConstraint(cid, physicsClientId=client)
                    pb.setCollisionFilterPair(p, robot, -1, -1, 1, physicsClientId=client)
            continue
        for p in PART_IDS:
            if (r, p) in welds:
                continue
            if options.adhesion_test == "aabb":
                for body in (p, robot):
                    if body not in boxes:
                        boxes[body] = pb.getAABB(body, physicsClientId=client)
                overlapping = _overlap(boxes[p], boxes[robot])
            else:
                overlapping = (p, robot) in touching
            if overlapping:
                welds[(r, p)] = _weld(client, p, robot, pos, orn)


def _weld(client: int, part: int, robot: int, pos: np.ndarray, orn: np.ndarray) -> int:
    """A fixed constraint holding the robot at its current pose relative to the part."""
    inv_pos, inv_orn = pb.invertTransform(pos[part].tolist(), orn[part].tolist())
    rel_pos, rel_orn = pb.multiplyTransforms(
        inv_pos, inv_orn, pos[robot].tolist(), orn[robot].tolist()
    )
    cid = pb.createConstraint(
        part,
        -1,
        robot,
        -1,
        pb.JOINT_FIXED,
        [0.0, 0.0, 0.0],
        rel_pos,
        [0.0, 0.0, 0.0],
        rel_orn,
        [0.0, 0.0, 0.0, 1.0],
        physicsClientId=client,
    )
    pb.changeConstraint(cid, maxForce=WELD_FORCE, physicsClientId=client)
    pb.setCollisionFilterPair(part, robot, -1, -1, 0, physicsClientId=client)
    return int(cid)
