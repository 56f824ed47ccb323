"""The robots' exteroceptive sensors and the positioning error, vectorised across worlds.

Shapes: W worlds; parts (W, 2, 3) positions and (W, 2, 3, 3) rotations; robots (W, 6, 3) and
(W, 6, 3, 3). Everything is analytic (spec: assembly.md "Sensors").

Proximity, exactly: for each other object the signed distance s from the robot's centre to the
object's surface (negative when the centre is inside it) and the nearest surface point q. The
object with the smallest s is the nearest; if s < 1 (the sensor sphere's radius) the depth
channel is clip(1 - s, 0, 2) / 2 (so a centre inside a part reads above 0.5), otherwise the
channels are the defaults 0, 0.5, 0.5. The angle channels use the unit vector u from the centre
to q in the robot's frame, literally as in the spec: theta = asin(u_z) / pi and
phi = (atan(u_y / u_x) + pi) / (2 pi) (atan, not atan2; u_x = 0 gives atan(+-inf)); when q is the
centre itself the angles keep their defaults. Other robots are spheres of radius 0.25, or of the
sensor sphere's radius 1.0 when ``sensor_spheres`` is on ([code]: robots see each other within
centre distance 2.0).
"""

from __future__ import annotations

import numpy as np

from evoplat_workers.assembly._world import (
    PART_LENGTH,
    PART_RADIUS,
    ROBOT_RADIUS,
    rotate,
    unrotate,
)

SENSOR_RANGE = 1.0
LIGHT_SOURCE_RADIUS = 0.2


def cylinder_surface(
    points: np.ndarray, centres: np.ndarray, axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to, and nearest surface point on, finite solid cylinders.

    Args:
        points: (..., 3) query points.
        centres: (..., 3) cylinder centres (broadcast against points).
        axes: (..., 3) unit axis directions.

    Returns:
        (...) signed distances (negative inside) and (..., 3) nearest surface points.
    """
    half = PART_LENGTH / 2
    rel = points - centres
    t = np.sum(rel * axes, axis=-1)
    radial = rel - t[..., None] * axes
    rho = np.sqrt(np.sum(radial * radial, axis=-1))
    safe = np.where(rho > 0, rho, 1.0)
    unit = radial / safe[..., None]
    # rho == 0: any direction perpendicular to the axis is a nearest side direction.
    fallback = np.cross(axes, np.where(np.abs(axes[..., :1]) < 0.9, [1.0, 0, 0], [0, 1.0, 0]))
    fallback = fallback / np.sqrt(np.sum(fallback * fallback, axis=-1))[..., None]
    unit = np.where((rho > 0)[..., None], unit, fallback)
    inside = (np.abs(t) <= half) & (rho <= PART_RADIUS)
    # Outside: clamp into the solid.
    tc = np.clip(t, -half, half)
    rc = np.minimum(rho, PART_RADIUS)
    outer = centres + tc[..., None] * axes + rc[..., None] * unit
    diff = points - outer
    outer_distance = np.sqrt(np.sum(diff * diff, axis=-1))
    # Inside: the nearer of the side and the caps.
    to_side = PART_RADIUS - rho
    to_cap = half - np.abs(t)
    side_point = centres + t[..., None] * axes + PART_RADIUS * unit
    cap_point = centres + (np.where(t >= 0, half, -half))[..., None] * axes + radial
    inner = np.where((to_side < to_cap)[..., None], side_point, cap_point)
    inner_distance = -np.minimum(to_side, to_cap)
    return (
        np.where(inside, inner_distance, outer_distance),
        np.where(inside[..., None], inner, outer),
    )


def sphere_surface(
    points: np.ndarray, centres: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to, and nearest surface point on, spheres (shapes as cylinder_surface)."""
    rel = points - centres
    dist = np.sqrt(np.sum(rel * rel, axis=-1))
    safe = np.where(dist > 0, dist, 1.0)
    unit = np.where((dist > 0)[..., None], rel / safe[..., None], np.array([1.0, 0, 0]))
    return dist - radius, centres + radius * unit


def proximity(
    part_pos: np.ndarray,
    part_rot: np.ndarray,
    robot_pos: np.ndarray,
    robot_rot: np.ndarray,
    *,
    sensor_spheres: bool,
) -> np.ndarray:
    """(W, 6, 3) proximity channels: depth / diameter, theta, phi."""
    count, robots, _ = robot_pos.shape
    axes = part_rot[..., :, 2]  # (W, 2, 3) the cylinders' local z in the world
    p = robot_pos[:, :, None, :]
    s_part, q_part = cylinder_surface(p, part_pos[:, None, :, :], axes[:, None, :, :])
    radius = SENSOR_RANGE if sensor_spheres else ROBOT_RADIUS
    s_rob, q_rob = sphere_surface(p, robot_pos[:, None, :, :], radius)
    self_mask = np.eye(robots, dtype=bool)[None]
    s_rob = np.where(self_mask, np.inf, s_rob)
    signed = np.concatenate([s_part, s_rob], axis=2)
    nearest_points = np.concatenate([q_part, q_rob], axis=2)
    which = np.argmin(signed, axis=2)  # first minimum: parts before robots, in id order
    s = np.take_along_axis(signed, which[..., None], axis=2)[..., 0]
    q = np.take_along_axis(nearest_points, which[..., None, None], axis=2)[:, :, 0, :]
    out = np.empty((count, robots, 3))
    out[..., 0] = np.where(s < SENSOR_RANGE, np.clip(SENSOR_RANGE - s, 0.0, 2 * SENSOR_RANGE), 0)
    out[..., 0] /= 2 * SENSOR_RANGE
    vec = unrotate(robot_rot, q - robot_pos)  # into the robot's frame
    norm = np.sqrt(np.sum(vec * vec, axis=-1))
    valid = (s < SENSOR_RANGE) & (norm > 0)
    u = vec / np.where(norm > 0, norm, 1.0)[..., None]
    theta = np.arcsin(np.clip(u[..., 2], -1.0, 1.0)) / np.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = u[..., 1] / u[..., 0]
    ratio = np.where(np.isnan(ratio), 0.0, ratio)
    phi = (np.arctan(ratio) + np.pi) / (2 * np.pi)
    out[..., 1] = np.where(valid, theta, 0.5)
    out[..., 2] = np.where(valid, phi, 0.5)
    return out


def light_positions(part_pos: np.ndarray, part_rot: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(W, 2, 3, 3) world positions of the light sources (part, colour, xyz)."""
    out: np.ndarray = part_pos[:, :, None, :] + rotate(part_rot[:, :, None], offsets[None])
    return out


def luminosity(
    lights: np.ndarray, robot_pos: np.ndarray, colours: np.ndarray, *, text: bool
) -> np.ndarray:
    """(W, 6) l: the sum over both parts' sources of each robot's colour.

    [code] 1/d^2 if d^2 > 0.2 else 1/0.2; [text] 1/d^2 if d > R else 1/R^2 (R = 0.2).
    """
    own = lights[:, :, colours, :]  # (W, 2, 6, 3)
    diff = own - robot_pos[:, None, :, :]
    d2 = np.sum(diff * diff, axis=-1)
    limit = LIGHT_SOURCE_RADIUS**2 if text else LIGHT_SOURCE_RADIUS
    term = np.where(d2 > limit, 1.0 / np.where(d2 > 0, d2, 1.0), 1.0 / limit)
    total: np.ndarray = term[:, 0, :] + term[:, 1, :]
    return total


def light_output(lum: np.ndarray, lum0: np.ndarray, *, text: bool) -> np.ndarray:
    """The light sensor: ln(l / l0) + 1 [code] or ln(l / l0) [text]."""
    value: np.ndarray = np.log(np.ascontiguousarray(lum / lum0))
    return value if text else value + 1.0


def positioning_error(lights: np.ndarray, *, squared: bool) -> np.ndarray:
    """(W,) E_p: sum over colours of the squared [code] (or plain) distance between the parts."""
    diff = lights[:, 0] - lights[:, 1]
    d2 = np.sum(diff * diff, axis=-1)
    per = d2 if squared else np.sqrt(d2)
    total: np.ndarray = per[:, 0] + per[:, 1] + per[:, 2]
    return total
