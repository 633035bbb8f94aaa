"""Where the agent's fruit positions come from.

An `Observer` turns the world into perceived fruit centres. The robot always knows its own cup
pose; only the fruit go through the observer. `GroundTruth` reads the simulator (training on
state, tests). Perception plugs in further observers (noise model, camera) behind the same
two methods, so the env, the agents and the baselines never ask where the numbers came from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vgpa_cli.sim.world import World, WorldState


@dataclass
class Perceived:
    target: np.ndarray
    """Estimated target centre (3,), world frame (m)."""
    obstacles: list[np.ndarray] = field(default_factory=list)
    """Estimated obstacle centres, in no promised order (a camera cannot name them)."""
    compute_time: float = 0.0
    """Wall-clock seconds spent perceiving (detection + localisation), for harvest time."""


class Observer(Protocol):
    name: str

    def reset(self, world: World, rng: np.random.Generator) -> None:
        """A new trial starts in `world`; draw any per-trial randomness from `rng`."""

    def perceive(self, world: World, state: WorldState) -> Perceived:
        """Fruit positions as this observer sees them now."""


class GroundTruth:
    """The simulator's own fruit positions."""

    name = "state"

    def reset(self, world: World, rng: np.random.Generator) -> None:
        pass

    def perceive(self, world: World, state: WorldState) -> Perceived:
        t0 = time.perf_counter()
        # the state's arrays are fresh every step, so no copies are needed
        out = Perceived(target=state.target.position,
                        obstacles=[o.position for o in state.obstacles])
        out.compute_time = time.perf_counter() - t0
        return out
