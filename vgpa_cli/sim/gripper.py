"""The swallowing gripper: an open-top cup driven in end-effector pose.

The cup is one rigid body: `wall_pieces` convex boxes in a ring plus a floor disc, its frame
at the end-effector point (the cavity centre, `ee_below_rim` under the rim). A fixed constraint
with a bounded force pulls it toward the commanded pose, so the cup pushes fruit by contact
and yields (rather than exploding) when it presses against something it cannot move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vgpa_cli.config import GripperConfig


@dataclass
class Gripper:
    uid: int
    constraint: int
    cfg: GripperConfig

    # the commanded pose, which the constraint pulls the body toward
    target_position: np.ndarray
    target_roll: float
    target_pitch: float


def cup_boxes(cfg: GripperConfig) -> list[tuple[tuple[float, float, float],
                                                  tuple[float, float, float], float]]:
    """The cup's pieces in its own frame (origin at the end-effector point, z up the axis):
    (half extents, centre, yaw about z) of each wall box and of the floor. The body is built
    of exactly these, and self-calibration registers the camera against exactly these."""
    n = cfg.wall_pieces
    wall_t = cfg.outer_radius - cfg.cavity_radius
    r_mid = cfg.cavity_radius + wall_t / 2.0
    # each box spans its sector's chord at the outer radius, so neighbours overlap: no gaps
    half_len = cfg.outer_radius * math.tan(math.pi / n)
    bottom = -(cfg.height - cfg.ee_below_rim)
    wall_hz = cfg.height / 2.0
    wall_cz = bottom + wall_hz
    out = []
    for k in range(n):
        a = 2.0 * math.pi * k / n
        out.append(((wall_t / 2.0, half_len, wall_hz),
                    (r_mid * math.cos(a), r_mid * math.sin(a), wall_cz), a))
    floor_hz = cfg.floor_thickness / 2.0
    out.append(((cfg.cavity_radius, cfg.cavity_radius, floor_hz),
                (0.0, 0.0, bottom + floor_hz), 0.0))
    return out


def build_gripper(client, cfg: GripperConfig, position, roll: float, pitch: float) -> Gripper:
    pieces = cup_boxes(cfg)
    shapes = [client.GEOM_BOX] * len(pieces)
    half_extents = [list(h) for h, _, _ in pieces]
    positions = [list(c) for _, c, _ in pieces]
    orientations = [client.getQuaternionFromEuler([0.0, 0.0, a]) for _, _, a in pieces]
    col = client.createCollisionShapeArray(
        shapeTypes=shapes, halfExtents=half_extents,
        collisionFramePositions=positions, collisionFrameOrientations=orientations,
    )
    vis = client.createVisualShapeArray(
        shapeTypes=shapes, halfExtents=half_extents,
        visualFramePositions=positions, visualFrameOrientations=orientations,
        rgbaColors=[list(cfg.rgba)] * len(shapes),
    )
    orn = client.getQuaternionFromEuler([roll, pitch, 0.0])
    uid = client.createMultiBody(
        baseMass=cfg.mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
        basePosition=list(position), baseOrientation=orn,
    )
    client.changeDynamics(uid, -1, lateralFriction=cfg.lateral_friction, linearDamping=0.0,
                          angularDamping=0.0)
    cid = client.createConstraint(
        uid, -1, -1, -1, client.JOINT_FIXED, [0, 0, 0], [0, 0, 0], list(position),
        childFrameOrientation=orn,
    )
    client.changeConstraint(cid, list(position), orn, maxForce=cfg.max_force)
    return Gripper(uid=uid, constraint=cid, cfg=cfg,
                   target_position=np.asarray(position, dtype=float),
                   target_roll=float(roll), target_pitch=float(pitch))


def drive(client, gripper: Gripper, position: np.ndarray, roll: float, pitch: float) -> None:
    """Move the constraint's target; the body follows under the bounded force."""
    orn = client.getQuaternionFromEuler([roll, pitch, 0.0])
    client.changeConstraint(gripper.constraint, [float(v) for v in position], orn,
                            maxForce=gripper.cfg.max_force)


def in_cavity(cfg: GripperConfig, ee, axis, point) -> bool:
    """Is `point` (an obstacle centre) inside the cup's cavity, a cylinder from the floor to the
    rim? Plain floats: it runs for every fruit at every control step."""
    dx, dy, dz = point[0] - ee[0], point[1] - ee[1], point[2] - ee[2]
    h = dx * axis[0] + dy * axis[1] + dz * axis[2]
    if not -(cfg.height - cfg.ee_below_rim) + cfg.floor_thickness <= h <= cfg.ee_below_rim:
        return False
    rx, ry, rz = dx - h * axis[0], dy - h * axis[1], dz - h * axis[2]
    return rx * rx + ry * ry + rz * rz < cfg.cavity_radius * cfg.cavity_radius
