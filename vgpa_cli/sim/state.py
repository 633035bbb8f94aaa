"""What the world looks like after a control step: the cup and every fruit, as ground truth.

Its own module so that the world (which builds it) and the judge (`sim.outcome`, which reads
it) both import it and neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class FruitState:
    position: np.ndarray
    velocity: np.ndarray
    rest: np.ndarray
    radius: float
    is_target: bool
    in_cavity: bool


@dataclass(slots=True)
class WorldState:
    """Ground truth after a control step: what the noise model and perception checks use.

    Built fresh every control step (plain slotted dataclasses: a frozen one cost ~2 µs per
    fruit to construct); treat it as read-only."""

    ee: np.ndarray
    ee_velocity: np.ndarray
    axis: np.ndarray
    roll: float
    pitch: float
    tilt: float
    """Angle of the cup axis from vertical (rad), measured from the body."""
    target: FruitState
    obstacles: tuple[FruitState, ...]
    sim_time: float
    step: int

    @property
    def fruits(self) -> tuple[FruitState, ...]:
        return (self.target, *self.obstacles)
