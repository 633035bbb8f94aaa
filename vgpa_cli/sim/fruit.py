"""A strawberry on a compliant peduncle.

PyBullet has no joint springs. The peduncle is a multibody: a static base at the attach point
and a universal joint (two revolute hinges, about x then y) carrying the fruit at the stem's
end. The joint motors are switched off, so gravity alone brings a pushed fruit back, and joint
damping set from a damping ratio settles it. A `JOINT_SPHERICAL` was tried first: its third
axis (twist about the stem) has the inertia of the sphere alone (~2e-6 kg·m²), friction from
the cup spun it up to PyBullet's 100 rad/s joint-velocity cap and the pendulum gained energy
until it flew about. The universal joint has no twist axis and stays calm. The stem itself is
visual only: fruit touch the cup and each other, never a stem.

**A fruit on a stand** (`FruitSpec.mount = "stand"`, the ladder's first rung): pushed aside,
it stays where it was pushed, as a block pushed across a table does. It is the same
multibody at the same place (so contacts, the cavity test, the stem-load watch and the judge
are the peduncle's), with one change: each hinge's velocity motor is left on at target
velocity 0 with a bounded torque, `FruitConfig.stand_hold` (1.5) × m·g·L. A velocity motor
with a bounded force is PyBullet's joint friction: below the bound the hinge does not turn
(so at rest the fruit does not move at all), above it it slips, and the motor's torque
opposes the motion. Gravity's torque on a displaced fruit is m·g·L·sin θ ≤ m·g·L, below the
bound at every angle, so nothing swings it back; the cup, driven with up to 40 N, moves it
with a push of about 1.5 × its weight at the fruit (0.06–0.15 N for 4–10 g), so it moves by
contact only and far below the 10 N damage limit. What was not done: a free fruit resting on
a static pedestal (the cup rises from below: a pedestal under the obstacle stands in its
path, and the cup would hit it, not the fruit); cancelling gravity with a force each physics
sub-step plus damping (a force outside the physics step loop, and a viscous hold creeps:
a damped fruit still drifts under any residual load, where dry friction holds exactly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vgpa_cli.config import FruitConfig
from vgpa_cli.scenarios.model import FruitSpec


FRUIT_LINK = 2
"""Link index of the fruit in its multibody (links 0 and 1 are the massless-ish hinges)."""
STEM_LINK = 1
"""The second hinge: its reaction carries everything below it, so it reads the stem's load
(`sim.monitor` reads it, z along the stem, every physics step the cup touches the fruit)."""


@dataclass
class Fruit:
    uid: int
    spec: FruitSpec
    is_target: bool

    @property
    def radius(self) -> float:
        return self.spec.radius


def build_fruit(client, spec: FruitSpec, cfg: FruitConfig, is_target: bool) -> Fruit:
    """Create the fruit multibody hanging at rest below `spec.attach`."""
    length, r = spec.peduncle_length, spec.radius
    col = client.createCollisionShape(
        client.GEOM_SPHERE, radius=r, collisionFramePosition=[0.0, 0.0, -length]
    )
    rgba = list(spec.color) + [1.0]
    vis = client.createVisualShapeArray(
        shapeTypes=[client.GEOM_SPHERE, client.GEOM_CYLINDER],
        radii=[r, cfg.stem_radius],
        lengths=[0.0, max(length - r, 1e-3)],
        rgbaColors=[rgba, list(cfg.stem_rgba)],
        visualFramePositions=[[0.0, 0.0, -length], [0.0, 0.0, -(length - r) / 2.0]],
    )
    hinge = cfg.hinge_mass
    uid = client.createMultiBody(
        baseMass=0.0,
        basePosition=list(spec.attach),
        linkMasses=[hinge, hinge, spec.mass],
        linkCollisionShapeIndices=[-1, -1, col],
        linkVisualShapeIndices=[-1, -1, vis],
        linkPositions=[[0.0, 0.0, 0.0]] * 3,
        linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * 3,
        linkInertialFramePositions=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -length]],
        linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 3,
        linkParentIndices=[0, 1, 2],
        linkJointTypes=[client.JOINT_REVOLUTE, client.JOINT_REVOLUTE, client.JOINT_PRISMATIC],
        linkJointAxis=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    )
    # Damping from the wanted damping ratio of this pendulum: c = 2ζ·sqrt(I·m·g·L), I = m·L².
    inertia = spec.mass * length * length
    damping = 2.0 * cfg.damping_ratio * (inertia * spec.mass * 9.81 * length) ** 0.5
    # a peduncle's hinges turn freely (the default velocity motor would hold the stem still:
    # switch it off); a stand's keep it as a dry friction above gravity's largest torque
    hold = cfg.stand_hold * spec.mass * 9.81 * length if spec.mount == "stand" else 0.0
    for joint in (0, 1):
        client.setJointMotorControl2(uid, joint, client.VELOCITY_CONTROL, force=hold)
        client.changeDynamics(uid, joint, jointDamping=damping)
    # The stem buckles: the prismatic joint along it may shorten (the fruit pushed up from
    # below rises) against a bounded hold, but never lengthen past the rest length (its lower
    # limit carries the fruit's weight and any pull, which the hinge above reads as tension).
    client.changeDynamics(uid, FRUIT_LINK, jointLowerLimit=0.0,
                          jointUpperLimit=cfg.buckle_travel * length)
    client.setJointMotorControl2(uid, FRUIT_LINK, client.POSITION_CONTROL, targetPosition=0.0,
                                 force=cfg.buckle_force, positionGain=0.2)
    client.changeDynamics(
        uid, FRUIT_LINK,
        linearDamping=cfg.linear_damping,
        angularDamping=cfg.angular_damping,
        lateralFriction=cfg.lateral_friction,
    )
    client.enableJointForceTorqueSensor(uid, STEM_LINK, True)
    return Fruit(uid=uid, spec=spec, is_target=is_target)


def fruit_position(client, fruit: Fruit) -> np.ndarray:
    """World position of the fruit centre (the link's centre of mass)."""
    return np.asarray(client.getLinkState(fruit.uid, FRUIT_LINK, computeLinkVelocity=0)[0], dtype=float)


def stem_angle(position, attach) -> float:
    """Angle of the stem from hanging straight down (rad)."""
    dx, dy, dz = attach[0] - position[0], attach[1] - position[1], attach[2] - position[2]
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n < 1e-9:
        return 0.0
    return math.acos(max(-1.0, min(1.0, dz / n)))
