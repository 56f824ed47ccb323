"""Assembly: the PyBullet world, welds, the simulator's components and determinism."""

from __future__ import annotations

import math
import multiprocessing
from dataclasses import replace

import numpy as np
import pybullet as pb
import pytest

from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._simulate import _adhesion, simulate_batch, simulate_trace
from evoplat_workers.assembly._world import PART_IDS, ROBOT_IDS, build, clients

from assembly_controllers import random_controller

SHORT = SimOptions(steps=200)


def test_empty_controller_positioning_error_and_fuel() -> None:
    """E_p(0) = 375; no connections: fuel use follows the CTRNN recurrence m <- tanh(m)."""
    result = simulate_batch([Controller.empty()], SimOptions())
    assert result["ep_min"][0] <= 375.0 + 1e-9
    trace = simulate_trace(Controller.empty(), SimOptions(steps=2))
    assert trace["ep"][0] == pytest.approx(375.0, rel=1e-12)
    m, used = -1.0, 0.0
    for _ in range(1040):
        m = math.tanh(m)
        force = 0.0 if m < -0.8 else (m + 0.8) / 1.8
        if force > 0 and used + 0.05 * force <= 10.0:
            used += 0.05 * force
    assert used > 9.9  # the budget runs out: the test would notice a thruster that never stops
    assert result["f_f"][0] == pytest.approx(6 * (2 - 2 * used / 10), rel=1e-9, abs=1e-9)
    text = simulate_batch([Controller.empty()], replace(SimOptions(), f_f_form="text", steps=100))
    m, used = -1.0, 0.0
    for _ in range(100):
        m = math.tanh(m)
        used += 0.05 * (m + 0.8) / 1.8
    assert text["f_f"][0] == pytest.approx(6 * (1 - used / 10), rel=1e-12)


def test_thruster_moves_the_robots_along_their_start_direction() -> None:
    # Wheel motors start at 0 and stay there (tanh(0) = 0): no spin, so the direction is fixed.
    still = replace(Controller.empty(), initial=(-1.0,) * 7 + (0.0,) * 3 + (-1.0,) * 2)
    trace = simulate_trace(still, SimOptions(steps=40))
    start, end = trace["robot_position"][0], trace["robot_position"][-1]
    moved = end - start
    for r in range(6):
        expected = np.array([0.0, start[r, 1], start[r, 2] - 0.25])
        expected /= np.linalg.norm(expected)
        # Body frame (0, y, z') turned -90 deg about z: world (y, 0, z').
        world = np.array([expected[1], 0.0, expected[2]])
        cos = float(moved[r] @ world / np.linalg.norm(moved[r]))
        assert cos == pytest.approx(1.0, abs=1e-6), r
    # Semi-implicit Euler in 2 substeps of dt / 2 per control step, robot mass 1.
    m, speed, dist = -1.0, 0.0, 0.0
    for _ in range(40):
        m = math.tanh(m)
        for _ in range(2):
            speed += 0.025 * (m + 0.8) / 1.8
            dist += speed * 0.025
    assert float(np.linalg.norm(moved[0])) == pytest.approx(dist, rel=1e-6)


def test_zero_gravity_drift_keeps_velocity() -> None:
    (client,) = clients(1)
    options = SimOptions()
    build(client, options)
    pb.resetBaseVelocity(PART_IDS[0], [0.3, -0.2, 0.1], [0.0, 0.05, 0.0], physicsClientId=client)
    pb.resetBaseVelocity(ROBOT_IDS[5], [0.0, 0.0, 0.4], [0.0, 0.0, 0.0], physicsClientId=client)
    for _ in range(1040):
        pb.stepSimulation(physicsClientId=client)
    lin, ang = pb.getBaseVelocity(PART_IDS[0], physicsClientId=client)
    np.testing.assert_allclose(lin, [0.3, -0.2, 0.1], rtol=1e-9)
    np.testing.assert_allclose(ang, [0.0, 0.05, 0.0], atol=1e-9)
    pos, _ = pb.getBasePositionAndOrientation(ROBOT_IDS[5], physicsClientId=client)
    np.testing.assert_allclose(pos, [0.0, 2.1, 2.1 + 0.4 * 52], rtol=1e-9)


def test_weld_holds_a_heavy_part_and_releases() -> None:
    (client,) = clients(1)
    options = SimOptions()
    build(client, options)
    robot = ROBOT_IDS[0]
    pb.resetBasePositionAndOrientation(
        robot, [4.8, 10.0, 3.0], [0.0, 0.0, 0.0, 1.0], physicsClientId=client
    )
    pos = np.array(
        [pb.getBasePositionAndOrientation(b, physicsClientId=client)[0] for b in range(8)]
    )
    orn = np.array(
        [pb.getBasePositionAndOrientation(b, physicsClientId=client)[1] for b in range(8)]
    )
    welds: dict[tuple[int, int], int] = {}
    adhesive = np.array([True] + [False] * 5)
    _adhesion(client, welds, adhesive, pos, orn, set(), options)
    assert list(welds) == [(0, 0)]  # AABB overlap with part 1 only
    pb.resetBaseVelocity(PART_IDS[0], [0.0, 0.0, 1.0], [0.0, 0.1, 0.0], physicsClientId=client)
    for _ in range(100):
        # The robot's strongest possible thrust against the weld.
        pb.applyExternalForce(
            robot, -1, [-1.0, 0, 0], [0, 0, 0], pb.LINK_FRAME, physicsClientId=client
        )
        pb.stepSimulation(physicsClientId=client)
    ppos, porn = pb.getBasePositionAndOrientation(PART_IDS[0], physicsClientId=client)
    rpos, rorn = pb.getBasePositionAndOrientation(robot, physicsClientId=client)
    inv = pb.invertTransform(ppos, porn)
    rel = pb.multiplyTransforms(inv[0], inv[1], rpos, rorn)
    inv0 = pb.invertTransform(pos[0].tolist(), orn[0].tolist())
    rel0 = pb.multiplyTransforms(inv0[0], inv0[1], pos[robot].tolist(), orn[robot].tolist())
    np.testing.assert_allclose(rel[0], rel0[0], atol=1e-2)
    assert abs(float(np.dot(rel[1], rel0[1]))) == pytest.approx(1.0, abs=1e-6)
    assert ppos[2] == pytest.approx(3.0 + 5.0, abs=0.05)  # the part still moves as before
    _adhesion(client, welds, np.zeros(6, dtype=bool), pos, orn, set(), options)
    assert welds == {}
    assert pb.getNumConstraints(physicsClientId=client) == 0
    pb.resetBaseVelocity(robot, [-1.0, 0.0, 0.0], [0, 0, 0], physicsClientId=client)
    before = pb.getBasePositionAndOrientation(robot, physicsClientId=client)[0]
    for _ in range(10):
        pb.stepSimulation(physicsClientId=client)
    after = pb.getBasePositionAndOrientation(robot, physicsClientId=client)[0]
    assert after[0] - before[0] == pytest.approx(-0.5, abs=1e-6)  # released: it flies free


def test_tether_pulls_a_pair_together_in_the_simulator() -> None:
    # Bias -> tether motor with a large weight: the tether is on from the first step; the
    # thruster is held off (bias -> thruster motor -10).
    c = replace(Controller.empty(), hidden_motor=((6, 5, 10.0), (6, 0, -10.0)))
    trace = simulate_trace(c, SimOptions(steps=30))
    gap = np.linalg.norm(trace["robot_position"][:, 1] - trace["robot_position"][:, 0], axis=1)
    assert trace["tether_on"][1:].all()
    assert gap[-1] < gap[0] - 0.5
    # No tether connection: its motor relaxes from tanh(-1) and stays < 0, so no pull, and
    # wheels alone do not move the centres.
    free = simulate_trace(replace(c, hidden_motor=((6, 0, -10.0),)), SimOptions(steps=30))
    gap_free = np.linalg.norm(free["robot_position"][:, 1] - free["robot_position"][:, 0], axis=1)
    np.testing.assert_allclose(gap_free, gap_free[0], atol=1e-9)


def test_batch_position_does_not_matter() -> None:
    a, b, c = random_controller(1), random_controller(2), random_controller(3)
    alone = simulate_batch([b], SHORT)
    mixed = simulate_batch([a, b, c], SHORT)
    again = simulate_batch([c, a, b, a], SHORT)
    for key in alone:
        assert alone[key][0] == mixed[key][1] == again[key][2], key
        assert mixed[key][0] == again[key][1] == again[key][3], key


def _in_child(seeds: list[int]) -> dict[str, list[float]]:
    out = simulate_batch([random_controller(s) for s in seeds], SHORT)
    return {k: v.tolist() for k, v in out.items()}


@pytest.mark.slow
def test_bit_identical_across_processes() -> None:
    seeds = [4, 5, 6]
    here = _in_child(seeds)
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        there = pool.apply(_in_child, (seeds,))
        reversed_there = pool.apply(_in_child, (seeds[::-1],))
    assert here == there
    for key in here:
        assert here[key] == reversed_there[key][::-1]
    # The random controllers are not trivial: something happened in these worlds.
    assert any(v > 0 for v in here["v_max"]) or any(v > 0 for v in here["f_a"])


@pytest.mark.slow
def test_full_runs_components_are_consistent() -> None:
    controllers = [random_controller(s) for s in range(7, 11)]
    result = simulate_batch(controllers, SimOptions())
    gate = result["v_max"] < 10
    np.testing.assert_array_equal(result["f_p"], np.where(gate, result["f_p_ungated"], 0.0))
    np.testing.assert_allclose(
        result["f_p_ungated"], np.maximum(0, 375 - result["ep_final"]), rtol=0, atol=0
    )
    assert (result["ep_min"] <= result["ep_final"]).all()
    assert ((result["f_a"] >= 0) & (result["f_a"] <= 6)).all()
    assert ((result["f_f"] >= 0) & (result["f_f"] <= 12)).all()
    # Every simulated robot of a random fleet burnt some fuel.
    assert (result["f_f"] < 12).all()


def test_skipped_pybullet_calls_do_not_change_results(monkeypatch: pytest.MonkeyPatch) -> None:
    """The shortcuts (no getAABB for far pairs, no velocity reads where no contact is possible)
    give bit-identical results to asking PyBullet every time."""
    import evoplat_workers.assembly._simulate as simulate

    controllers = [random_controller(s) for s in (14, 17, 21, 29)] + [Controller.empty()]
    options = SimOptions(steps=400)
    fast = simulate_batch(controllers, options)
    reads = {"velocity": 0}
    original = pb.getBaseVelocity

    def counted(*args: object, **kwargs: object) -> object:
        reads["velocity"] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(simulate, "_AABB_REACH", math.inf)
    monkeypatch.setattr(simulate, "_CONTACT_SLACK", math.inf)
    monkeypatch.setattr(pb, "getBaseVelocity", counted)
    slow = simulate_batch(controllers, options)
    assert reads["velocity"] == 8 * len(controllers) * options.steps  # every body, every step
    for key in fast:
        np.testing.assert_array_equal(fast[key], slow[key], err_msg=key)
    # The worlds were not trivial: there were collisions and welds.
    assert (fast["v_max"] > 0).sum() >= 2
    assert fast["f_a"].sum() > 0


def test_a_broken_speed_bound_falls_back_to_reading_every_velocity(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import evoplat_workers.assembly._simulate as simulate

    controllers = [random_controller(s) for s in (14, 17)]
    options = SimOptions(steps=300)
    honest = simulate_batch(controllers, options)
    honest_trace = simulate_trace(controllers[1], options)
    monkeypatch.setattr(simulate, "_CONTACT_SLACK", -math.inf)  # never thinks a contact possible
    broken = simulate_batch(controllers, options)
    broken_trace = simulate_trace(controllers[1], options)
    assert (honest["v_max"] > 0).all()
    for key in honest:
        np.testing.assert_array_equal(honest[key], broken[key], err_msg=key)
    assert honest_trace.keys() == broken_trace.keys()
    for key in honest_trace:
        np.testing.assert_array_equal(honest_trace[key], broken_trace[key], err_msg=key)


def test_a_client_forgets_what_ran_in_it_before() -> None:
    """Each evaluation rebuilds its world: a world that welded and collided leaves nothing
    behind for the next evaluation in the same client."""
    busy, quiet = random_controller(1), random_controller(2)
    first = simulate_batch([quiet], SHORT)
    simulate_batch([busy, busy], SimOptions(steps=300))
    again = simulate_batch([quiet], SHORT)
    for key in first:
        assert first[key][0] == again[key][0], key
