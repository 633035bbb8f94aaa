"""The one owner of a PyBullet client (panda-gym style): nothing else calls `pybullet` globals.

Each `World` makes its own client in DIRECT mode, so several worlds (envs, workers) live in one
process without sharing state.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import inspect
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence file descriptors 1 and 2 for a moment: PyBullet's C code prints its build time
    on import and `argv[0]=` on every connect, which would land in the middle of CLI output."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError, AttributeError):  # no real descriptors (some test runners)
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        _flush_c_stdio()  # C's printf buffers: flush them into /dev/null, not into our output
        for fd, target in zip(saved, (1, 2)):
            os.dup2(fd, target)
            os.close(fd)


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


with _quiet_stdout():
    import pybullet as p
from pybullet_utils import bullet_client  # noqa: E402

from vgpa_cli.config import PhysicsConfig  # noqa: E402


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
    with _quiet_stdout():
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
