"""The robots' exteroceptive sensors and the positioning error, vectorised across worlds.

Shapes: W worlds; parts (W, 2, 3) positions and (W, 2, 3, 3) rotations; robots (W, 6, 3) and
(W, 6, 3, 3). Everything is analytic (spec: assembly.md "Sensors").

Proximity, exactly: for each other object the signed distance s from the robot's centre to the
object's surface (negative when the centre is inside it) and the nearest surface point q. The
object with the smallest s is the nearest; if s < 1 (the sensor sphere's radius) the depth
channel is clip(1 - s, 0, 2) / 2 (so a centre inside a part reads above 0.5), otherwise the
channels are the defaults 0, 0.5, 0.5. The angle channels use the unit vector u from the centre
to q in the robot's frame: theta = asin(u_z) / pi + 0.5 and phi = (atan2(u_y, u_x) + pi) / (2 pi),
both in [0, 1]; when q is the centre itself the angles keep their defaults. The spec writes
theta = asin(z) / pi and phi = (atan(y / x) + pi) / (2 pi) but also "scaled to [0, 1]" with the
default 0.5: the spec's theta formula lies in [-0.5, 0.5]; evoplat adds 0.5 so that it lies in
[0, 1] with the default 0.5. Likewise atan(y / x) lies in [-pi/2, pi/2] (phi in [0.25, 0.75], and
opposite directions such as +-x read the same); the + pi and / 2 pi only scale to [0, 1] for the
full-circle atan2, which evoplat uses (phi = 0.5 along robot-frame +x, 0.75 along +y, 0.25
along -y, 1 along -x; zeros are made positive first, so straight up or down reads 0.5). Other
robots are spheres of radius 0.25, or of the sensor sphere's radius 1.0 when ``sensor_spheres``
is on ([code]: robots see each other within centre distance 2.0).
"""

from __future__ import annotations

import numpy as np

from evoplat_workers.assembly._world import (
    PART_LENGTH,
    PART_RADIUS,
    PARTS,
    ROBOT_RADIUS,
    rotate,
    unrotate,
)

SENSOR_RANGE = 1.0
LIGHT_SOURCE_RADIUS = 0.2


_ADD = np.add.reduce  # np.sum without its Python wrapper (the same reduction)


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
    t = _ADD(rel * axes, axis=-1)
    radial = rel - t[..., None] * axes
    rho = np.sqrt(_ADD(radial * radial, axis=-1))
    off_axis = rho > 0
    if off_axis.all():
        unit = radial / rho[..., None]
    else:
        unit = radial / np.where(off_axis, rho, 1.0)[..., None]
        # rho == 0: any direction perpendicular to the axis is a nearest side direction.
        fallback = np.cross(axes, np.where(np.abs(axes[..., :1]) < 0.9, [1.0, 0, 0], [0, 1.0, 0]))
        fallback = fallback / np.sqrt(_ADD(fallback * fallback, axis=-1))[..., None]
        unit = np.where(off_axis[..., None], unit, fallback)
    inside = (np.abs(t) <= half) & (rho <= PART_RADIUS)
    # Outside: clamp into the solid.
    tc = np.minimum(np.maximum(t, -half), half)
    rc = np.minimum(rho, PART_RADIUS)
    outer = centres + tc[..., None] * axes + rc[..., None] * unit
    diff = points - outer
    outer_distance = np.sqrt(_ADD(diff * diff, axis=-1))
    if not inside.any():  # the usual case: skip the inside branch (np.where would pick outer)
        return outer_distance, outer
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
    dist = np.sqrt(_ADD(rel * rel, axis=-1))
    away = dist > 0
    unit = np.where(away[..., None], rel / np.where(away, dist, 1.0)[..., None], [1.0, 0, 0])
    return dist - radius, centres + radius * unit


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}


def proximity(
    part_pos: np.ndarray,
    part_rot: np.ndarray,
    robot_pos: np.ndarray,
    robot_rot: np.ndarray,
    *,
    sensor_spheres: bool,
) -> np.ndarray:
    """(W, 6, 3) proximity channels: depth / diameter, theta, phi."""
    return proximity_and_gap(
        part_pos, part_rot, robot_pos, robot_rot, sensor_spheres=sensor_spheres
    )[0]


def proximity_and_gap(
    part_pos: np.ndarray,
    part_rot: np.ndarray,
    robot_pos: np.ndarray,
    robot_rot: np.ndarray,
    *,
    sensor_spheres: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """The proximity channels and (W,) the smallest gap between a robot's body and another body.

    The gap is the distance between the surfaces of the nearest robot-part or robot-robot pair
    (negative when they overlap); it lets the simulator skip work where no contact is possible.
    """
    count, robots, _ = robot_pos.shape
    grid = _GRIDS.get((count, robots))
    if grid is None:
        grid = _GRIDS[(count, robots)] = (
            np.arange(count)[:, None],
            np.arange(robots)[None, :],
            np.arange(robots),
        )
    rows, cols, diagonal = grid
    # Contiguous, fully broadcast operands: numpy's loops are much faster on those than on
    # strided views broadcast along a trailing axis of 3 (elementwise: the same numbers).
    shape = (count, robots, PARTS, 3)
    p = np.ascontiguousarray(np.broadcast_to(robot_pos[:, :, None, :], shape))
    centres = np.ascontiguousarray(np.broadcast_to(part_pos[:, None, :, :], shape))
    axes = np.ascontiguousarray(np.broadcast_to(part_rot[:, None, :, :, 2], shape))
    s_part, q_part = cylinder_surface(p, centres, axes)
    radius = SENSOR_RANGE if sensor_spheres else ROBOT_RADIUS
    s_rob, q_rob = sphere_surface(robot_pos[:, :, None, :], robot_pos[:, None, :, :], radius)
    s_rob[:, diagonal, diagonal] = np.inf  # not itself
    signed = np.concatenate([s_part, s_rob], axis=2)
    # Surface gaps: s is measured from the robot's centre to the part's surface or to the other
    # robot's sphere of the given radius.
    gap = np.minimum(
        s_part.min(axis=(1, 2)) - ROBOT_RADIUS, s_rob.min(axis=(1, 2)) + (radius - 2 * ROBOT_RADIUS)
    )
    which = np.argmin(signed, axis=2)  # first minimum: parts before robots, in id order
    s = signed[rows, cols, which]
    q = np.concatenate([q_part, q_rob], axis=2)[rows, cols, which]
    near = s < SENSOR_RANGE
    out = np.empty((count, robots, 3))
    depth = np.minimum(np.maximum(SENSOR_RANGE - s, 0.0), 2 * SENSOR_RANGE)
    out[..., 0] = np.where(near, depth, 0)
    out[..., 0] /= 2 * SENSOR_RANGE
    vec = unrotate(robot_rot, q - robot_pos)  # into the robot's frame
    norm = np.sqrt(_ADD(vec * vec, axis=-1))
    nonzero = norm > 0
    valid = near & nonzero
    u = vec / np.where(nonzero, norm, 1.0)[..., None]
    theta = np.arcsin(np.minimum(np.maximum(u[..., 2], -1.0), 1.0)) / np.pi + 0.5
    # + 0.0 turns -0.0 into +0.0, so that atan2's result never depends on the sign of a zero.
    phi = (np.arctan2(u[..., 1] + 0.0, u[..., 0] + 0.0) + np.pi) / (2 * np.pi)
    out[..., 1] = np.where(valid, theta, 0.5)
    out[..., 2] = np.where(valid, phi, 0.5)
    return out, gap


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
    d2 = _ADD(diff * diff, axis=-1)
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
    d2 = _ADD(diff * diff, axis=-1)
    per = d2 if squared else np.sqrt(d2)
    total: np.ndarray = per[:, 0] + per[:, 1] + per[:, 2]
    return total
