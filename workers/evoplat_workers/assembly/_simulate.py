"""Batched simulation of the assembly task and its fitness components (spec: assembly.md).

W controllers are simulated together, one PyBullet DIRECT client per world (every world at the
origin), the clients kept warm in a per-process pool (``_world.clients``); each evaluation resets
its client and rebuilds the world, so what ran before in a client cannot matter. Sensors, the
CTRNN and the actuator laws are numpy operations across all worlds; only reading the state,
applying forces, welds and stepping are per-world PyBullet calls.

Speed (results are bit-identical to asking PyBullet everything every step; a test checks it):
only non-zero forces and torques are applied; getAABB is asked only for robot-part pairs whose
centres are close enough for their boxes to overlap (``_AABB_REACH``); the velocities before a
step are read only in worlds where a contact is possible in that step, judged from a bound on
every body's speed and the smallest surface gap (``_CONTACT_SLACK``). The velocities serve only
the contacts reported after the step, and should a contact be reported in a world whose
velocities were not read, the batch is simulated again reading every velocity: the bound can
cost time, never change a result (it is not airtight: a contact that comes and goes within the
first substep leaves no contact point yet changes the velocities; no fallback happened in about
150 random full evaluations). The world is rebuilt for each evaluation (about 3 ms per world, a
few per cent of an evaluation) rather than restored with saveState/restoreState.

Per control step: read the state -> sensors -> CTRNN -> actuators (thrust, wheels, tether forces,
welds made or destroyed) -> read the velocities (where a contact is possible, see above) ->
step (``substeps`` physics steps) -> collect the contacts (the collision speed uses the
velocities read before the step; the contact list also serves the [text] adhesion test of the
next step).

Choices this module makes where the spec is silent:
- Sensors are read at the start of each of the 1040 steps; F_L and F_X average those 1040
  readings. E_p(t) is taken at the start of every step and once after the last one (1041
  values); E_p(final) is the last of them.
- The tether's l_prev is the pair's centre distance at the previous step whether or not the
  tether was on (at the first step l_prev = l). A robot can be welded to both parts.
- The thruster force is applied along +d at the robot's centre; the [text] body axis is the body
  -x axis, which points towards the parts (+y in the world) at the start.
- The collision gate applies to both forms of F_P.

The [code]/[text] options and where the spec is silent on the proximity angles: ``_options``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from evoplat_workers.assembly._actuators import FUEL_BUDGET, WHEEL_BUDGET, tether_tension
from evoplat_workers.assembly._actuators import thrust as thrust_law
from evoplat_workers.assembly._actuators import wheels as wheel_law
from evoplat_workers.assembly._adhesion import adhesion as _adhesion
from evoplat_workers.assembly._ctrnn import Controller, ControllerBatch
from evoplat_workers.assembly._fitness import (
    PAIR_OF_ROBOT,
    coherence,
    fuel_left,
    positioning,
    robot_sum,
    speed_gate,
)
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._pybullet import pb
from evoplat_workers.assembly._sensors import (
    light_output,
    light_positions,
    luminosity,
    positioning_error,
    proximity_and_gap,
)
from evoplat_workers.assembly._world import (
    PART_IDS,
    PARTS,
    ROBOT_COLOURS,
    ROBOT_IDS,
    ROBOT_MASS,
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
_A = slice(0, None, 2)  # robots 0, 2, 4: the first of each pair
_B = slice(1, None, 2)
_PAIR_OF_ROBOT = np.array(PAIR_OF_ROBOT)
_BODIES = (*PART_IDS, *ROBOT_IDS)
# No world axis separates a robot's centre from a part's by more than this while their
# bounding boxes (getAABB) overlap: a part's box reaches at most the half-diagonal of its
# bounding box, sqrt(2.5^2 + 2.5^2 + 5^2) = 6.12, from its centre (Bullet's btCylinderShape
# box, margin included), a robot's 0.25 (measured: 5.54 and 0.25); 7.0 leaves a margin.
_AABB_REACH = 7.0
# Every point of a part is within this of its centre (the half-diagonal of its bounding box,
# sqrt(2.5^2 + 2.5^2 + 5^2) = 6.12, rounded up).
_PART_REACH = 6.2
# Added to the distance two bodies can close in one step before a contact is thought possible.
_CONTACT_SLACK = 0.5


def thruster_directions(kind: str) -> np.ndarray:
    """(6, 3) unit thrust directions in the robots' body frames."""
    if kind == "body-axis":
        return np.tile([-1.0, 0.0, 0.0], (ROBOTS, 1))
    raw = np.column_stack([np.zeros(ROBOTS), ROBOT_POSITIONS[:, 1], ROBOT_POSITIONS[:, 2] - 0.25])
    unit: np.ndarray = raw / np.sqrt(np.sum(raw * raw, axis=1))[:, None]
    return unit


_CLIENTS_LOCK = threading.Lock()
"""Held for a whole simulation: the process's PyBullet clients (``_world.clients``) are shared,
and a simulation started in another thread (the dashboard serves replays from a thread pool)
would reset and rebuild a world in the middle of this one."""


def simulate_batch(controllers: Sequence[Controller], options: SimOptions) -> dict[str, np.ndarray]:
    """Simulate each controller's fleet once; one float64 array per component (COMPONENTS)."""
    if not controllers:
        return {name: np.zeros(0) for name in COMPONENTS}
    with _CLIENTS_LOCK:
        try:
            return _simulate(controllers, options, None)
        except _BoundViolated:
            return _simulate(controllers, options, None, shortcuts=False)


def simulate_trace(controller: Controller, options: SimOptions) -> dict[str, np.ndarray]:
    """One simulation with per-step arrays for a replay, plus the final components.

    Keys: ``part_position`` (T+1, 2, 3), ``part_orientation`` (T+1, 2, 4) quaternions xyzw,
    ``robot_position`` (T+1, 6, 3), ``robot_orientation`` (T+1, 6, 4), ``ep`` (T+1,),
    ``tether_on`` (T, 3), ``welded`` (T, 6, 2) (after the step's adhesion), ``fuel_used`` (T, 6),
    ``v_max_t`` (T,) running maximum, ``f_l_t`` and ``f_x_t`` (T,) running values of those
    components, and every component of ``simulate_batch`` as a 0-d array under its own name.
    """
    trace: dict[str, list[Any]] = {}
    with _CLIENTS_LOCK:
        try:
            result = _simulate([controller], options, trace)
        except _BoundViolated:
            trace.clear()
            result = _simulate([controller], options, trace, shortcuts=False)
    out = {k: np.asarray(v) for k, v in trace.items()}
    out.update({k: np.asarray(v[0]) for k, v in result.items()})
    return out


def _read_state(ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(W, 8, 3) positions and (W, 8, 4) orientations of every body."""
    get = pb.getBasePositionAndOrientation
    states = [get(b, physicsClientId=client) for client in ids for b in _BODIES]
    count = len(states)
    flat = chain.from_iterable
    pos = np.fromiter(flat(state[0] for state in states), np.float64, 3 * count)
    orn = np.fromiter(flat(state[1] for state in states), np.float64, 4 * count)
    return pos.reshape(len(ids), len(_BODIES), 3), orn.reshape(len(ids), len(_BODIES), 4)


def _surface_speed(states: list[Any]) -> float:
    """The largest surface speed of the bodies: |v| + |omega| _PART_REACH for a part, |v| for a
    robot (a sphere's spin does not move its surface relative to its centre)."""
    robot = 0.0  # the largest squared robot speed
    for v, _ in states[PARTS:]:
        robot = max(robot, v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    fastest = math.sqrt(robot)
    for v, omega in states[:PARTS]:
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + _PART_REACH * math.sqrt(
            omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]
        )
        fastest = max(fastest, speed)
    return fastest


class _BoundViolated(Exception):
    """A contact where the speed bound said none was possible (its velocities were not read)."""


@dataclass
class _Worlds:
    """A batch of worlds between two control steps: what each step reads and changes."""

    ids: list[int]
    net: ControllerBatch
    used: np.ndarray  # (W, 6) fuel used
    wheel: np.ndarray  # (W, 6, 3) wheel speeds
    tension: np.ndarray  # (W, 3) what the tether sensors read
    welds: list[dict[tuple[int, int], int]]  # per world: (robot, part) -> constraint id
    welded: np.ndarray  # (W, 6, 2) the welds, as an array
    ever: np.ndarray  # (W, 6) robots that have ever been welded
    v_max: list[float]  # the fastest relative speed at a contact so far
    touching: list[set[tuple[int, int]]]  # the bodies in contact after the last step
    light_sum: np.ndarray  # (W, 6) running sums of the F_L and F_X terms
    prox_sum: np.ndarray
    ep: np.ndarray  # (W, T + 1) E_p of every state
    bound: np.ndarray  # (W,) a bound on every surface speed, valid where ``known``
    known: np.ndarray
    l0: np.ndarray | None = None  # luminosity at the start
    length_prev: np.ndarray | None = None  # the tethers' lengths at the last step

    @classmethod
    def start(cls, controllers: Sequence[Controller], options: SimOptions) -> _Worlds:
        count = len(controllers)
        ids = clients(count)
        for client in ids:
            build(client, options)
        return cls(
            ids=ids,
            net=ControllerBatch(controllers, ROBOTS),
            used=np.zeros((count, ROBOTS)),
            wheel=np.zeros((count, ROBOTS, 3)),
            tension=np.zeros((count, 3)),
            welds=[{} for _ in range(count)],
            welded=np.zeros((count, ROBOTS, PARTS), dtype=bool),
            ever=np.zeros((count, ROBOTS), dtype=bool),
            v_max=[0.0] * count,
            touching=[set() for _ in range(count)],
            light_sum=np.zeros((count, ROBOTS)),
            prox_sum=np.zeros((count, ROBOTS)),
            ep=np.zeros((count, options.steps + 1)),
            bound=np.zeros(count),  # every body is at rest at the start
            known=np.ones(count, dtype=bool),
        )


@dataclass
class _Reading:
    """The bodies' state at the start of a control step, as the sensors see it."""

    pos: np.ndarray
    orn: np.ndarray
    part_pos: np.ndarray
    part_rot: np.ndarray
    robot_pos: np.ndarray
    robot_rot: np.ndarray
    lights: np.ndarray


@dataclass
class _Actuation:
    """What the motors do in one control step, and which PyBullet calls that takes."""

    forces: list[Any]  # (W, 6, 3) as lists, for PyBullet
    torques: list[Any]
    robot_pos: list[Any]
    push: list[list[bool]]  # a force to apply (robot)
    twist: list[list[bool]]  # a torque to apply
    adhesive: np.ndarray  # (W, 6) adhesion on
    candidate: np.ndarray | None  # (W, 6, 2) welds that may be made
    adhere: list[bool]  # worlds where a weld may be made or destroyed
    need: list[bool]  # worlds whose velocities are read before the step (a contact is possible)
    kick: list[float]  # per world: the most any applied force changes a speed in the step
    tether_on: np.ndarray


def _simulate(
    controllers: Sequence[Controller],
    options: SimOptions,
    trace: dict[str, list[Any]] | None,
    *,
    shortcuts: bool = True,
) -> dict[str, np.ndarray]:
    """Every world of the batch, control step by control step: read the state, sense, control,
    actuate, step the physics and look at the contacts; then the fitness components."""
    worlds = _Worlds.start(controllers, options)
    offsets = light_offsets()
    directions = thruster_directions(options.thruster_direction)
    for t in range(options.steps + 1):
        reading = _read(worlds, t, options, offsets, trace)
        if t == options.steps:
            break
        sensors, clearance = _sense(worlds, reading, options)
        motors = worlds.net.step(sensors, tanh_sensors=options.tanh_sensors)
        act = _actuate(worlds, reading, motors, clearance, directions, options, shortcuts)
        for w, client in enumerate(worlds.ids):
            _step_world(worlds, w, client, reading, act, options)
        worlds.ever |= worlds.welded.any(axis=2)
        if trace is not None:
            _record_step(trace, worlds, act, t)
    return _components(worlds, options)


def _read(
    worlds: _Worlds,
    t: int,
    options: SimOptions,
    offsets: np.ndarray,
    trace: dict[str, list[Any]] | None,
) -> _Reading:
    """The bodies' positions and orientations, the light sources', and E_p at state ``t``."""
    pos, orn = _read_state(worlds.ids)
    rot = rotation_matrices(orn)  # elementwise: the same numbers as per body
    reading = _Reading(
        pos=pos,
        orn=orn,
        part_pos=pos[:, :PARTS],
        part_rot=rot[:, :PARTS],
        robot_pos=pos[:, PARTS:],
        robot_rot=rot[:, PARTS:],
        lights=light_positions(pos[:, :PARTS], rot[:, :PARTS], offsets),
    )
    worlds.ep[:, t] = positioning_error(
        reading.lights, squared=options.positioning_error == "squared"
    )
    if trace is not None:
        _record(trace, pos, orn, worlds.ep[0, t])
    return reading


def _sense(
    worlds: _Worlds, reading: _Reading, options: SimOptions
) -> tuple[np.ndarray, np.ndarray]:
    """The 10 sensors of every robot (and the robots' clearance from the parts); adds this
    step's F_L and F_X terms to their sums."""
    prox, clearance = proximity_and_gap(
        reading.part_pos,
        reading.part_rot,
        reading.robot_pos,
        reading.robot_rot,
        sensor_spheres=options.sensor_spheres,
    )
    text_light = options.light_output == "text"
    lum = luminosity(reading.lights, reading.robot_pos, ROBOT_COLOURS, text=text_light)
    if worlds.l0 is None:
        worlds.l0 = lum.copy()
    light = light_output(lum, worlds.l0, text=text_light)
    sensors = np.empty((len(worlds.ids), ROBOTS, 10))
    sensors[..., 0:3] = prox
    sensors[..., 3] = light
    sensors[..., 4] = worlds.welded.sum(axis=2)
    sensors[..., 5:8] = worlds.wheel / WHEEL_BUDGET
    sensors[..., 8] = 1.0 - 2.0 * worlds.used / FUEL_BUDGET
    sensors[..., 9] = worlds.tension[:, _PAIR_OF_ROBOT] / 50.0
    worlds.light_sum += light if options.f_l_form == "text" else np.maximum(light + 2.0, 0.0)
    worlds.prox_sum += prox[..., 0] if options.f_x_form == "text" else 1.0 - prox[..., 0]
    return sensors, clearance


def _actuate(
    worlds: _Worlds,
    reading: _Reading,
    motors: np.ndarray,
    clearance: np.ndarray,
    directions: np.ndarray,
    options: SimOptions,
    shortcuts: bool,
) -> _Actuation:
    """The motors' forces and torques (thrusters, wheels, tethers), the adhesion they ask for,
    and which PyBullet calls are needed to do it."""
    dt = options.dt
    robot_pos, robot_rot, part_pos = reading.robot_pos, reading.robot_rot, reading.part_pos
    force, worlds.used = thrust_law(np.ascontiguousarray(motors[..., 0]), worlds.used, dt)
    torque, worlds.wheel = wheel_law(np.ascontiguousarray(motors[..., 1:4]), worlds.wheel, dt)
    diff = robot_pos[:, _B] - robot_pos[:, _A]
    length = np.sqrt(np.add.reduce(diff * diff, axis=-1))
    if worlds.length_prev is None:
        worlds.length_prev = length
    pull, on = tether_tension(motors[:, _A, 5], motors[:, _B, 5], length, worlds.length_prev)
    worlds.length_prev = length
    worlds.tension = np.where(on, pull, worlds.tension) if options.tether_sensor_holds else pull
    # rotate(R, d) for the fixed body-frame directions: R[..., :, i] * d_i summed as rotate does.
    d0, d1, d2 = (np.ascontiguousarray(directions[:, i : i + 1]) for i in range(3))
    along = robot_rot[..., :, 0] * d0 + robot_rot[..., :, 1] * d1 + robot_rot[..., :, 2] * d2
    forces = force[..., None] * along
    tug = pull[..., None] * (diff / length[..., None])
    forces[:, _A] += tug
    forces[:, _B] -= tug
    torques = rotate(robot_rot, torque)
    adhesive = motors[..., 4] > 0

    # Only the PyBullet calls that do something: a force or torque that is not zero, and the
    # adhesion of worlds where a weld may be made or destroyed (the order of the calls within
    # a world is unchanged, so the constraint ids and the solver's order are too).
    welded = worlds.welded
    candidate: np.ndarray | None = None
    if adhesive.any():
        candidate = adhesive[..., None] & ~welded
        if options.adhesion_test == "aabb":
            # Pairs whose bounding boxes cannot overlap (see _AABB_REACH): no getAABB.
            gap = np.abs(robot_pos[:, :, None, :] - part_pos[:, None, :, :]).max(axis=3)
            if shortcuts:
                candidate &= ~(gap > _AABB_REACH)
        adhere = candidate.any(axis=2) | (~adhesive & welded.any(axis=2))
    else:
        adhere = np.asarray(welded.any(axis=2))
    # Where no contact is possible in this step, the velocities before it are not needed.
    # ``bound`` is an upper bound on the speed of every body's surface (a part's |v| plus
    # |omega| times _PART_REACH, a robot's |v|), valid while ``known``; without contacts or
    # welds only the applied forces change it, by at most |F| dt / m per step. Two bodies
    # whose surfaces are ``gap`` apart cannot meet within the step if
    # gap > 2 * 2 (bound + kick) dt + _CONTACT_SLACK (twice the largest relative
    # displacement, plus far more than Bullet's contact thresholds and margins).
    diff_parts = part_pos[:, 0] - part_pos[:, 1]
    part_gap = np.sqrt(np.add.reduce(diff_parts * diff_parts, axis=-1)) - 2 * _PART_REACH
    kick = np.sqrt(np.add.reduce(forces * forces, axis=-1)).max(axis=1) * (dt / ROBOT_MASS)
    reach = 4.0 * (worlds.bound + kick) * dt + _CONTACT_SLACK
    apart = np.minimum(clearance, part_gap) > reach  # False for NaN: then read
    count = len(worlds.ids)
    need = ~(worlds.known & apart) if shortcuts else np.ones(count, bool)
    worlds.bound += kick
    return _Actuation(
        forces=forces.tolist(),
        torques=torques.tolist(),
        robot_pos=robot_pos.tolist(),
        push=(np.not_equal(force, 0) | np.not_equal(pull[:, _PAIR_OF_ROBOT], 0)).tolist(),
        twist=np.asarray(torque.any(axis=2)).tolist(),
        adhesive=adhesive,
        candidate=candidate,
        adhere=np.asarray(adhere.any(axis=1)).tolist(),
        need=need.tolist(),
        kick=kick.tolist(),
        tether_on=on,
    )


def _step_world(
    worlds: _Worlds, w: int, client: int, reading: _Reading, act: _Actuation, options: SimOptions
) -> None:
    """World ``w``: apply the forces and torques, make and break welds, step the physics, and
    take the fastest relative speed at its new contacts into v_max."""
    push, twist, forces, torques = act.push[w], act.twist[w], act.forces[w], act.torques[w]
    for r in range(ROBOTS):
        if push[r]:
            pb.applyExternalForce(
                ROBOT_IDS[r], -1, forces[r], act.robot_pos[w][r], pb.WORLD_FRAME,
                physicsClientId=client,
            )  # fmt: skip
        if twist[r]:
            pb.applyExternalTorque(
                ROBOT_IDS[r], -1, torques[r], pb.WORLD_FRAME, physicsClientId=client
            )
    welds = worlds.welds[w]
    if act.adhere[w]:
        _adhesion(
            client,
            welds,
            act.adhesive[w],
            reading.pos[w],
            reading.orn[w],
            worlds.touching[w],
            options,
            np.zeros((ROBOTS, PARTS), dtype=bool) if act.candidate is None else act.candidate[w],
        )
        worlds.welded[w] = False
        for r, p in welds:
            worlds.welded[w, r, p] = True
    read = act.need[w] or bool(welds)
    if read:
        states = [pb.getBaseVelocity(b, physicsClientId=client) for b in _BODIES]
        velocity = [state[0] for state in states]
    pb.stepSimulation(physicsClientId=client)
    contacts = pb.getContactPoints(physicsClientId=client)
    if not contacts:
        if worlds.touching[w]:
            worlds.touching[w] = set()
        if welds:
            worlds.known[w] = False  # the welds' constraint forces changed the velocities
        elif read:
            worlds.bound[w] = _surface_speed(states) + act.kick[w]
            worlds.known[w] = True
        return
    if not read:
        raise _BoundViolated
    worlds.known[w] = False
    worlds.touching[w] = seen = set()
    for contact in contacts:
        a, b = contact[1], contact[2]
        if a > b:
            a, b = b, a
        if (a, b) in seen:
            continue
        seen.add((a, b))
        if a < PARTS <= b and worlds.welded[w, b - PARTS, a]:
            continue
        va, vb = velocity[a], velocity[b]
        speed = math.sqrt((va[0] - vb[0]) ** 2 + (va[1] - vb[1]) ** 2 + (va[2] - vb[2]) ** 2)
        if speed > worlds.v_max[w]:
            worlds.v_max[w] = speed


def _record_step(trace: dict[str, list[Any]], worlds: _Worlds, act: _Actuation, t: int) -> None:
    trace.setdefault("tether_on", []).append(act.tether_on[0].copy())
    trace.setdefault("welded", []).append(worlds.welded[0].copy())
    trace.setdefault("fuel_used", []).append(worlds.used[0].copy())
    trace.setdefault("v_max_t", []).append(worlds.v_max[0])
    trace.setdefault("f_l_t", []).append(robot_sum(worlds.light_sum / (t + 1))[0])
    trace.setdefault("f_x_t", []).append(robot_sum(worlds.prox_sum / (t + 1))[0])


def _components(worlds: _Worlds, options: SimOptions) -> dict[str, np.ndarray]:
    """The fitness components of every world (see :mod:`._fitness`)."""
    ep, steps = worlds.ep, options.steps
    v = np.array(worlds.v_max)
    ungated = positioning(ep[:, 0], ep[:, -1], ep.min(axis=1), options.f_p_form)
    return {
        "f_p": np.where(speed_gate(v), ungated, 0.0),
        "f_p_ungated": ungated,
        "f_l": robot_sum(worlds.light_sum / steps),
        "f_x": robot_sum(worlds.prox_sum / steps),
        "f_a": worlds.ever.sum(axis=1).astype(np.float64),
        "f_f": robot_sum(fuel_left(worlds.used, options.f_f_form)),
        "f_c": coherence(v),
        "v_max": v,
        "ep_final": ep[:, -1].copy(),
        "ep_min": ep.min(axis=1),
    }


def _record(trace: dict[str, list[Any]], pos: np.ndarray, orn: np.ndarray, ep: float) -> None:
    trace.setdefault("part_position", []).append(pos[0, :PARTS].copy())
    trace.setdefault("part_orientation", []).append(orn[0, :PARTS].copy())
    trace.setdefault("robot_position", []).append(pos[0, PARTS:].copy())
    trace.setdefault("robot_orientation", []).append(orn[0, PARTS:].copy())
    trace.setdefault("ep", []).append(ep)
