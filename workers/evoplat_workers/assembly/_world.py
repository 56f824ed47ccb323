"""The assembly world in PyBullet (spec: assembly.md "World"): geometry, building, client pool.

Body ids in every world: 0 and 1 the parts, 2..7 the robots, robot 2i and 2i + 1 forming pair
i (the one at z = -2.1 first). The robots use maximal coordinates (plain rigid bodies): PyBullet
supports continuous collision detection only for those. The parts are multibodies: a fixed
constraint between two maximal-coordinate bodies ignores its frame orientations (it snaps the
robot to the part's orientation), while one from a multibody part to a rigid robot keeps the
relative pose it was created at.
"""

from __future__ import annotations

import math

import numpy as np

from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._pybullet import pb

PART_LENGTH = 10.0
PART_RADIUS = 2.5
PART_MASS = 1000.0
ROBOT_RADIUS = 0.25
ROBOT_MASS = 1.0
ROBOTS = 6
PARTS = 2
PART_IDS = (0, 1)
ROBOT_IDS = tuple(range(PARTS, PARTS + ROBOTS))

PART_POSITIONS = np.array([[10.0, 10.0, 3.0], [-10.0, 10.0, 3.0]])
# A PyBullet cylinder's axis is its local z: turn it to (-1, 0, 0) and (1, 0, 0).
PART_ORIENTATIONS = np.array(
    [
        [0.0, -math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)],
        [0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)],
    ]
)
ROBOT_POSITIONS = np.array(
    [[0.0, (i - 1) * 2.1, z] for i in range(3) for z in (-2.1, 2.1)], dtype=np.float64
)
ROBOT_ORIENTATION = np.array([0.0, 0.0, -math.sin(math.pi / 4), math.cos(math.pi / 4)])
ROBOT_COLOURS = np.array([i for i in range(3) for _ in range(2)])
PAIRS = ((0, 1), (2, 3), (4, 5))


def light_sources_at_start() -> np.ndarray:
    """(2 parts, 3 colours, 3) world positions of the light sources at the start."""
    out = np.zeros((2, 3, 3))
    for k in range(3):
        theta = 2 * math.pi * k / 3
        out[0, k] = (5.0, 10.0 - 2.5 * math.cos(theta), 3.0 + 2.5 * math.sin(theta))
        out[1, k] = (-5.0, 10.0 + 2.5 * math.cos(theta), 3.0 - 2.5 * math.sin(theta))
    return out


def rotation_matrices(quaternions: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of (..., 4) unit quaternions (x, y, z, w)."""
    x, y, z, w = (quaternions[..., i] for i in range(4))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    xw, yw, zw = x * w, y * w, z * w
    out = np.empty((*quaternions.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (yy + zz)
    out[..., 0, 1] = 2 * (xy - zw)
    out[..., 0, 2] = 2 * (xz + yw)
    out[..., 1, 0] = 2 * (xy + zw)
    out[..., 1, 1] = 1 - 2 * (xx + zz)
    out[..., 1, 2] = 2 * (yz - xw)
    out[..., 2, 0] = 2 * (xz - yw)
    out[..., 2, 1] = 2 * (yz + xw)
    out[..., 2, 2] = 1 - 2 * (xx + yy)
    return out


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions (x, y, z, w)."""
    ax, ay, az, aw = (a[..., i] for i in range(4))
    bx, by, bz, bw = (b[..., i] for i in range(4))
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def rotate(rot: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """R v for (..., 3, 3) rotations and (..., 3) vectors, summed in a fixed order.

    Written out instead of einsum or matmul so that a world's numbers never depend on the
    shape of the batch it is in.
    """
    out: np.ndarray = (
        rot[..., :, 0] * vectors[..., 0:1]
        + rot[..., :, 1] * vectors[..., 1:2]
        + rot[..., :, 2] * vectors[..., 2:3]
    )
    return out


def unrotate(rot: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """R^T v, like ``rotate``."""
    out: np.ndarray = (
        rot[..., 0, :] * vectors[..., 0:1]
        + rot[..., 1, :] * vectors[..., 1:2]
        + rot[..., 2, :] * vectors[..., 2:3]
    )
    return out


def light_offsets() -> np.ndarray:
    """(2, 3, 3) light source positions in their part's frame."""
    rot = rotation_matrices(PART_ORIENTATIONS)
    start = light_sources_at_start()
    return unrotate(rot[:, None], start - PART_POSITIONS[:, None, :])


def set_physics(client: int, options: SimOptions) -> None:
    """Every engine parameter; called after each reset, which zeroes some of them."""
    pb.setGravity(0, 0, 0, physicsClientId=client)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=options.dt,
        numSubSteps=options.substeps,
        deterministicOverlappingPairs=1,
        physicsClientId=client,
    )


def build(client: int, options: SimOptions) -> None:
    """Reset the client's world and build the parts and robots at their start poses."""
    pb.resetSimulation(physicsClientId=client)
    set_physics(client, options)
    cylinder = pb.createCollisionShape(
        pb.GEOM_CYLINDER, radius=PART_RADIUS, height=PART_LENGTH, physicsClientId=client
    )
    sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=ROBOT_RADIUS, physicsClientId=client)
    for i in range(PARTS):
        body = pb.createMultiBody(
            PART_MASS,
            cylinder,
            -1,
            PART_POSITIONS[i].tolist(),
            PART_ORIENTATIONS[i].tolist(),
            useMaximalCoordinates=False,
            physicsClientId=client,
        )
        assert body == PART_IDS[i]
    for i in range(ROBOTS):
        body = pb.createMultiBody(
            ROBOT_MASS,
            sphere,
            -1,
            ROBOT_POSITIONS[i].tolist(),
            ROBOT_ORIENTATION.tolist(),
            useMaximalCoordinates=True,
            physicsClientId=client,
        )
        assert body == ROBOT_IDS[i]
    for body in (*PART_IDS, *ROBOT_IDS):
        pb.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=client)
    if options.ccd:
        for body in ROBOT_IDS:
            pb.changeDynamics(
                body,
                -1,
                ccdSweptSphereRadius=0.9 * ROBOT_RADIUS,
                contactProcessingThreshold=0.0,
                physicsClientId=client,
            )


_POOL: list[int] = []


def clients(count: int) -> list[int]:
    """``count`` warm PyBullet DIRECT clients of this process (created on first use)."""
    while len(_POOL) < count:
        _POOL.append(pb.connect(pb.DIRECT))
    return _POOL[:count]
