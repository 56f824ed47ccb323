"""Assembly: the CTRNN, the actuator laws and the analytic sensors against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evoplat_workers.assembly._actuators import tether_tension, thrust, wheels
from evoplat_workers.assembly._ctrnn import Controller, ControllerBatch
from evoplat_workers.assembly._sensors import (
    cylinder_surface,
    light_output,
    light_positions,
    luminosity,
    positioning_error,
    proximity,
    proximity_and_gap,
)
from evoplat_workers.assembly._world import (
    PART_ORIENTATIONS,
    PART_POSITIONS,
    ROBOT_COLOURS,
    ROBOT_ORIENTATION,
    ROBOT_POSITIONS,
    light_offsets,
    light_sources_at_start,
    rotation_matrices,
)

PART_ROT = rotation_matrices(PART_ORIENTATIONS)[None]
PART_POS = PART_POSITIONS[None]


def robots_at(positions: list[tuple[float, float, float]]) -> tuple[np.ndarray, np.ndarray]:
    pos = np.array(positions, dtype=np.float64)[None]
    rot = np.broadcast_to(rotation_matrices(ROBOT_ORIENTATION), (1, len(positions), 3, 3))
    return pos, np.ascontiguousarray(rot)


def far_robots(first: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Robot 0 at ``first``, the others far from everything and from each other."""
    return robots_at([first] + [(100.0 * k, -100.0, 0.0) for k in range(1, 6)])


# --- geometry -----------------------------------------------------------------------------


def test_positioning_error_starts_at_375() -> None:
    lights = light_positions(PART_POS, PART_ROT, light_offsets())
    np.testing.assert_allclose(lights[0], light_sources_at_start(), atol=1e-12)
    assert positioning_error(lights, squared=True)[0] == pytest.approx(375.0, rel=1e-12)
    assert positioning_error(lights, squared=False)[0] == pytest.approx(3 * math.sqrt(125))


def test_part_axes_point_at_each_other() -> None:
    axes = PART_ROT[0, :, :, 2]
    np.testing.assert_allclose(axes, [[-1, 0, 0], [1, 0, 0]], atol=1e-12)


def test_cylinder_distance_outside_and_inside() -> None:
    centre, axis = np.array([0.0, 0, 0]), np.array([1.0, 0, 0])
    points = np.array(
        [
            [0.0, 4.0, 0.0],  # beside the curved side: 4 - 2.5
            [7.0, 0.0, 0.0],  # beyond a cap: 7 - 5
            [8.0, 6.5, 0.0],  # beyond the rim: hypot(3, 4)
            [1.0, 2.0, 0.0],  # inside, nearer the side (0.5) than the cap (4)
            [4.5, 0.0, 1.0],  # inside, nearer the cap (0.5) than the side (1.5)
        ]
    )
    s, q = cylinder_surface(points, centre, axis)
    np.testing.assert_allclose(s, [1.5, 2.0, 5.0, -0.5, -0.5], atol=1e-12)
    np.testing.assert_allclose(
        q, np.array([[0, 2.5, 0], [5, 0, 0], [5, 2.5, 0], [1, 2.5, 0], [5, 0, 1]]), atol=1e-12
    )


def test_proximity_near_a_part() -> None:
    # Robot 0 0.6 in front of part 1's inner face (x = 5), on its axis: depth 0.4 of 1.
    pos, rot = far_robots((4.4, 10.0, 3.0))
    out = proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=True)
    assert out[0, 0, 0] == pytest.approx(0.4 / 2)
    # The closest point is at world +x; the robot is turned -90 deg about z, so in its frame
    # the point is at +y: theta = asin(0) / pi + 0.5 = 0.5,
    # phi = (atan2(1, 0) + pi) / 2pi = (pi/2 + pi) / 2pi = 0.75.
    assert out[0, 0, 1] == pytest.approx(0.5, abs=1e-12)
    assert out[0, 0, 2] == pytest.approx(0.75)
    np.testing.assert_allclose(out[0, 1:], [[0.0, 0.5, 0.5]] * 5)


def test_proximity_centre_inside_a_part() -> None:
    # 0.3 inside the curved side of part 2 (axis x, radius 2.5 about (y, z) = (10, 3)).
    pos, rot = far_robots((-10.0, 10.0, 3.0 + 2.2))
    out = proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=True)
    assert out[0, 0, 0] == pytest.approx((1.0 + 0.3) / 2)
    # The nearest surface point is straight up (world +z), which the z rotation keeps:
    # theta = asin(1) / pi + 0.5 = 1; phi = (atan2(0, 0) + pi) / 2pi = 0.5.
    assert out[0, 0, 1] == pytest.approx(1.0)
    assert out[0, 0, 2] == pytest.approx(0.5)


def test_proximity_angles_cover_the_whole_sphere() -> None:
    # Robot 1 1.5 from robot 0 along world (-1/2, 1/2, sqrt(2)/2). The robots are turned -90 deg
    # about z, so a world vector (x, y, z) is (-y, x, z) in their frames: robot 0 sees the
    # nearest point of robot 1's sensor sphere along (-1/2, -1/2, sqrt(2)/2), robot 1 sees
    # robot 0's along (1/2, 1/2, -sqrt(2)/2).
    #   robot 0: theta = asin(sqrt(2)/2) / pi + 0.5 = 1/4 + 1/2 = 0.75,
    #            phi = (atan2(-1/2, -1/2) + pi) / 2pi = (-3pi/4 + pi) / 2pi = 1/8
    #            (the spec's atan(y / x) would give (pi/4 + pi) / 2pi = 5/8, the same as robot 1);
    #   robot 1: theta = -1/4 + 1/2 = 0.25, phi = (pi/4 + pi) / 2pi = 5/8.
    offset = 1.5 * np.array([-0.5, 0.5, math.sqrt(0.5)])
    first = (0.0, -50.0, 0.0)
    sx, sy, sz = (float(v) for v in np.array(first) + offset)
    second = (sx, sy, sz)
    pos, rot = robots_at([first, second, (50, 50, 50), (60, 50, 50), (70, 50, 50), (80, 0, 0)])
    out = proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=True)
    np.testing.assert_allclose(out[0, 0], [0.25, 0.75, 1 / 8], atol=1e-12)
    np.testing.assert_allclose(out[0, 1], [0.25, 0.25, 5 / 8], atol=1e-12)
    # Along robot-frame -x (world +y) phi = (atan2(0, -1) + pi) / 2pi = 1, along -y (world -x)
    # (atan2(-1, 0) + pi) / 2pi = 1/4, along +x (world -y) 1/2; theta 1/2 in the plane.
    for world, phi in (((0.0, 1.5, 0.0), 1.0), ((-1.5, 0.0, 0.0), 0.25), ((0.0, -1.5, 0.0), 0.5)):
        pos[0, 1] = np.array(first) + np.array(world)
        out = proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=True)
        np.testing.assert_allclose(out[0, 0], [0.25, 0.5, phi], atol=1e-12)
    # The robots with nothing near read the defaults 0, 0.5, 0.5.
    np.testing.assert_array_equal(out[0, 2:], [[0.0, 0.5, 0.5]] * 4)


def test_proximity_between_robots_with_and_without_sensor_spheres() -> None:
    pos, rot = robots_at(
        [(0.0, -50.0, 0.0), (0.0, -48.5, 0.0), (50, 50, 50), (60, 50, 50), (70, 50, 50), (80, 0, 0)]
    )
    spheres = proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=True)
    bodies = proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=False)
    # 1.5 apart: the sensor spheres overlap by 0.5; the bodies are 1.25 from the centre.
    assert spheres[0, 0, 0] == pytest.approx(0.5 / 2)
    assert spheres[0, 1, 0] == pytest.approx(0.5 / 2)
    assert bodies[0, 0, 0] == 0.0
    # At 0.9 apart a body surface is 0.65 from the centre: depth 0.35.
    pos[0, 1] = (0.0, -49.1, 0.0)
    assert proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=False)[0, 0, 0] == (
        pytest.approx(0.35 / 2)
    )


def test_light_against_hand_computation() -> None:
    lights = light_positions(PART_POS, PART_ROT, light_offsets())
    pos = ROBOT_POSITIONS[None].copy()
    start = light_sources_at_start()
    expected = []
    for r in range(6):
        k = ROBOT_COLOURS[r]
        d2 = [float(np.sum((start[p, k] - pos[0, r]) ** 2)) for p in range(2)]
        expected.append(sum(1 / d for d in d2))
    lum = luminosity(lights, pos, ROBOT_COLOURS, text=False)
    np.testing.assert_allclose(lum[0], expected, rtol=1e-13)
    assert light_output(lum, lum, text=False) == pytest.approx(np.ones((1, 6)))
    assert light_output(lum, lum, text=True) == pytest.approx(np.zeros((1, 6)))
    # Saturation: [code] 1/0.2 once d^2 <= 0.2; [text] 1/0.04 once d <= 0.2.
    pos[0, 0] = start[0, 0] + np.array([0.0, 0.0, 0.3])  # d^2 = 0.09
    far = 1 / float(np.sum((start[1, 0] - pos[0, 0]) ** 2))
    assert luminosity(lights, pos, ROBOT_COLOURS, text=False)[0, 0] == pytest.approx(5 + far)
    assert luminosity(lights, pos, ROBOT_COLOURS, text=True)[0, 0] == pytest.approx(1 / 0.09 + far)
    pos[0, 0] = start[0, 0] + np.array([0.0, 0.0, 0.1])
    assert luminosity(lights, pos, ROBOT_COLOURS, text=True)[0, 0] == pytest.approx(
        25 + far, rel=1e-6
    )


# --- actuator laws -----------------------------------------------------------------------


def test_thruster_threshold_and_force() -> None:
    m = np.array([-1.0, -0.8000001, -0.8, -0.7, 0.0, 1.0])
    force, used = thrust(m, np.zeros(6), 0.05)
    np.testing.assert_allclose(force, [0, 0, 0, 0.1 / 1.8, 0.8 / 1.8, 1.0], atol=1e-15)
    np.testing.assert_allclose(used, 0.05 * force)


def test_fuel_budget_stops_the_thruster() -> None:
    used = np.array([9.96, 9.95, 10.0])
    force, after = thrust(np.ones(3), used, 0.05)  # each would add 0.05
    np.testing.assert_allclose(force, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(after, [9.96, 10.0, 10.0])


def test_wheel_budget_blocks_and_unwinds() -> None:
    momentum = np.zeros(3)
    applied = 0
    for _ in range(20):  # torque 0.08, impulse 0.004 per step: 12 steps fit in 0.05
        torque, momentum = wheels(np.array([0.8, 0.0, -0.5]), momentum, 0.05)
        applied += int(torque[0] != 0)
    assert applied == 12
    assert momentum[0] == pytest.approx(0.048)
    assert abs(momentum[2]) <= 0.05
    torque, momentum = wheels(np.array([-1.0, 0.0, 0.0]), momentum, 0.05)
    assert torque[0] == pytest.approx(-0.1)
    assert momentum[0] == pytest.approx(0.043)


def test_tether_pulls_but_never_pushes() -> None:
    a = np.array([0.5, 0.5, 0.5, -0.1, 0.5, 0.01])
    b = np.array([0.2, 0.9, 0.5, 0.9, -0.5, 0.01])
    length = np.array([4.0, 4.0, 3.0, 4.0, 4.0, 3.0])
    prev = np.array([4.0, 3.0, 4.0, 4.0, 4.0, 4.0])
    tension, on = tether_tension(a, b, length, prev)
    assert on.tolist() == [True, True, True, False, False, True]
    np.testing.assert_allclose(tension, [10.0, 25.0 + 10 / 3, 25.0 - 2.5, 0, 0, 0.0])
    assert (tension >= 0).all()


# --- CTRNN --------------------------------------------------------------------------------


def test_empty_controller_relaxes_like_the_recurrence() -> None:
    net = ControllerBatch([Controller.empty()])
    value = -1.0
    for _ in range(50):
        value = math.tanh(value)
        motors = net.step(np.zeros((1, 6, 10)))
        np.testing.assert_allclose(motors, value, rtol=1e-12)
    assert value > -0.8


def test_ctrnn_against_a_loop_over_neurons() -> None:
    rng = np.random.default_rng(3)
    sh = tuple((int(rng.integers(11)), int(rng.integers(6)), float(rng.normal())) for _ in range(8))
    hh = tuple((int(rng.integers(6)), int(rng.integers(6)), float(rng.normal())) for _ in range(6))
    hm = tuple((int(rng.integers(7)), int(rng.integers(6)), float(rng.normal())) for _ in range(8))
    tau = tuple(float(x) for x in rng.uniform(0.5, 2, 12))
    alpha = tuple(float(x) for x in rng.uniform(-1, 1, 12))
    initial = tuple(float(x) for x in rng.uniform(-1, 1, 12))
    c = Controller(tau, alpha, initial, sh, hh, hm)
    net = ControllerBatch([Controller.empty(), c])
    v = list(initial)  # hidden 0..5, motor 0..5
    for step in range(5):
        sensors = rng.normal(size=(2, 6, 10))
        out = net.step(sensors)
        s = [*sensors[1, 2].tolist(), 1.0]
        total = [0.0] * 12
        for src, dst, w in sh:
            total[dst] += w * s[src]
        for src, dst, w in hh:
            total[dst] += w * v[src]
        for src, dst, w in hm:
            total[6 + dst] += w * (1.0 if src == 6 else v[src])
        v = [math.tanh(alpha[i] * v[i] + tau[i] * total[i]) for i in range(12)]
        np.testing.assert_allclose(out[1, 2], v[6:], rtol=1e-12, err_msg=f"step {step}")


def test_tanh_sensors_option() -> None:
    c = Controller((1.0,) * 12, (0.0,) * 12, (0.0,) * 12, ((3, 0, 1.0),), (), ((0, 0, 1.0),))
    net = ControllerBatch([c])
    sensors = np.full((1, 6, 10), 2.0)
    net.step(sensors, tanh_sensors=True)
    out = net.step(sensors, tanh_sensors=True)
    assert out[0, 0, 0] == pytest.approx(math.tanh(math.tanh(math.tanh(2.0))))


def test_controller_rejects_bad_connections() -> None:
    with pytest.raises(ValueError):
        Controller((1.0,) * 12, (1.0,) * 12, (-1.0,) * 12, ((11, 0, 1.0),), (), ())
    with pytest.raises(ValueError):
        Controller((1.0,) * 11, (1.0,) * 12, (-1.0,) * 12, (), (), ())


def test_proximity_gap_is_the_nearest_surface_distance() -> None:
    # Robot 0 1.2 in front of part 1's inner face (x = 5): its body surface is 0.95 from the
    # part; robot 1 1.5 from robot 2 (bodies 1.0 apart); the others far away.
    pos, rot = robots_at(
        [
            (3.8, 10.0, 3.0),
            (0.0, -50.0, 0.0),
            (0.0, -48.5, 0.0),
            (50, 50, 50),
            (70, 50, 50),
            (90, 0, 0),
        ]
    )
    for spheres in (True, False):
        out, gap = proximity_and_gap(PART_POS, PART_ROT, pos, rot, sensor_spheres=spheres)
        np.testing.assert_array_equal(
            out, proximity(PART_POS, PART_ROT, pos, rot, sensor_spheres=spheres)
        )
        assert gap[0] == pytest.approx(0.95)
    pos[0, 0] = (4.9, 10.0, 3.0)  # the body overlaps the part by 0.15
    assert proximity_and_gap(PART_POS, PART_ROT, pos, rot, sensor_spheres=True)[1][0] == (
        pytest.approx(-0.15)
    )
