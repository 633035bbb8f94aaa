"""The one owner of a PyBullet client (panda-gym style): nothing else calls `pybullet` globals.

Each `World` makes its own `BulletClient` in DIRECT mode, so several worlds (envs, workers)
live in one process without sharing state.
"""

from __future__ import annotations

import pybullet as p
from pybullet_utils import bullet_client

from vgpa_cli.config import PhysicsConfig


def make_client(physics: PhysicsConfig) -> bullet_client.BulletClient:
    """A headless client set to the configured step, gravity and solver."""
    client = bullet_client.BulletClient(connection_mode=p.DIRECT)
    client.resetSimulation()
    client.setGravity(0.0, 0.0, physics.gravity)
    client.setPhysicsEngineParameter(
        fixedTimeStep=physics.time_step,
        numSubSteps=0,
        numSolverIterations=physics.solver_iterations,
        deterministicOverlappingPairs=1,
    )
    return client
