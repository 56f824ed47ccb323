"""Adhesion: welding a robot to a part it touches (a fixed constraint), and letting go."""

from __future__ import annotations

from typing import Any

import numpy as np

from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._pybullet import pb
from evoplat_workers.assembly._world import PART_IDS, ROBOT_IDS, ROBOTS

WELD_FORCE = 1e9
"""The weld constraint's maximum force: a weld holds whatever the thrusters do."""


def adhesion(
    client: int,
    welds: dict[tuple[int, int], int],
    adhesive: np.ndarray,
    pos: np.ndarray,
    orn: np.ndarray,
    touching: set[tuple[int, int]],
    options: SimOptions,
    candidate: np.ndarray | None = None,
) -> None:
    """Make the welds of robots whose adhesive is on and destroy those of robots whose is off.

    ``candidate`` (6, 2), if given, marks the (robot, part) pairs that may be welded now; the
    others are skipped without asking PyBullet (the caller has shown that they cannot pass the
    test). The order of the PyBullet calls is the same either way.
    """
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
            if (r, p) in welds or (candidate is not None and not candidate[r, p]):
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


def _overlap(a: tuple[Any, Any], b: tuple[Any, Any]) -> bool:
    return all(a[0][i] <= b[1][i] and b[0][i] <= a[1][i] for i in range(3))
