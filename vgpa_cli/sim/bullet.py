"""The one owner of a PyBullet client (panda-gym style): nothing else calls `pybullet` globals.

Each `World` makes its own client in DIRECT mode, so several worlds (envs, workers) live in one
process without sharing state.
"""

from __future__ import annotations

import functools
import inspect

import pybullet as p
from pybullet_utils import bullet_client

from vgpa_cli.config import PhysicsConfig


class Client(bullet_client.BulletClient):
    """`BulletClient` that binds each function once.

    The stock client builds a new `functools.partial` (after an `inspect.isbuiltin` check) on
    every attribute access; at ~40 PyBullet calls per control step that was a third of the
    env's overhead. Here the partial is made once and stored on the instance, so later lookups
    never reach `__getattr__`.
    """

    def __getattr__(self, name):
        attribute = getattr(p, name)
        if inspect.isbuiltin(attribute):
            client = self.__dict__.get("_client", -1)
            if name == "disconnect":
                def disconnect(_f=attribute, _self=self):
                    _self.__dict__.pop("_bound", None)
                    result = _f(physicsClientId=client)
                    _self._client = -1
                    return result
                return disconnect

            bound = functools.partial(attribute, physicsClientId=client)
            object.__setattr__(self, name, bound)
            return bound
        return attribute


def make_client(physics: PhysicsConfig) -> Client:
    """A headless client set to the configured step, gravity and solver."""
    client = Client(connection_mode=p.DIRECT)
    client.resetSimulation()
    client.setGravity(0.0, 0.0, physics.gravity)
    client.setPhysicsEngineParameter(
        fixedTimeStep=physics.time_step,
        numSubSteps=0,
        numSolverIterations=physics.solver_iterations,
        deterministicOverlappingPairs=1,
    )
    return client
