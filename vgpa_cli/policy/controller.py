"""The greedy hierarchy a robot runs: π^H chooses an option, that option's actor acts.

Greedy all the way: the high level asks g^H = (0, 1) (harvest) and takes argmax Q; the
option's own low-level actor (π_push or π_grasp) acts deterministically. An option ends when
its sub-goal is reached *as perceived* (`env.perceived_reached()`: Eqs. 8–10 on the perceived
achieved goal) or after its step cap, and the high level then chooses again. Every decision
reads only the perceived observation and the env's perception hooks (`perceived_reached`,
`vision_guided_option`, `current_observation`, `set_option`), never the true world.

Whether the true world agreed when an option ended (`OptionRecord.achieved`) is measured by
whoever installs a `measure` (`evaluation.measure`): bookkeeping for validation and
diagnosis, never an input, and nothing this module computes.

For diagnosis, `schedule` takes the options from elsewhere with the same low level:
`vision` (the vision-guided option of Eq. 3's module — push while the perceived ROI holds an
obstacle) or `grasp` (grasp only: learnt direct picking). That separates what the high level
costs from what the low level can do.

The networks come in as callables (`actors`, and `high` with a `greedy` method), so this
module needs neither the learner that trained them nor the simulator it acts in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from vgpa_cli.policy.observation import (
    GRASP, HARVEST_GOAL, available_options, high_level_obs, scale_obs,
)

SCHEDULES = ("policy", "vision", "grasp")


class OptionValues(Protocol):
    """π^H as the controller uses it (DIOL's nets, or an exported graph)."""

    def greedy(self, state: np.ndarray, goal: np.ndarray,
               available: np.ndarray | None = None) -> int: ...


Measure = Callable[[Any, dict[str, np.ndarray] | None, dict | None], bool]
"""(env, observation at the option's end or None, the trial's last info or None) → whether
the ending option's sub-goal held in the true world (`evaluation.measure`)."""


@dataclass
class OptionRecord:
    option: int
    source: str
    steps: int = 0
    reached: bool = False
    """The perceived sub-goal test held (what ended the option)."""
    achieved: bool = False
    """The sub-goal held in the true world when the option ended (only with a `measure`)."""


@dataclass
class HierarchicalController:
    """`Controller` protocol of `vgpa_cli.evaluation.protocol`: begin_trial / act."""

    high: OptionValues
    actors: dict[int, Callable[[dict[str, np.ndarray]], np.ndarray]]
    """Per option: its deterministic low-level action in [−1, 1] for one observation
    (leading axis 1)."""
    caps: dict[int, int]
    name: str = "vgpa"
    schedule: str = "policy"
    """Where options come from: `policy` (π^H, the method itself), `vision`, `grasp`."""
    goal: np.ndarray = field(default_factory=lambda: HARVEST_GOAL.copy())
    initiation_sets: bool = False
    """π^H chooses among the options whose initiation set holds the state
    (`policy.observation.available_options`, the setting `high.initiation_sets`)."""
    push_open: str = "way"
    """Where the push's initiation set holds (the setting `high.push_initiation`)."""
    measure: Measure | None = None
    """Fills `OptionRecord.achieved` (measurement only; None: not measured)."""
    options: list[OptionRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule '{self.schedule}' ({', '.join(SCHEDULES)})")

    def begin_trial(self, env) -> None:
        self.options = []

    def act(self, env, obs: dict[str, np.ndarray]) -> np.ndarray:
        cur = self.options[-1] if self.options else None
        if cur is not None:
            cur.reached = env.perceived_reached()
        if cur is None or cur.reached or cur.steps >= self.caps[cur.option]:
            if cur is not None and self.measure is not None:
                cur.achieved = self.measure(env, obs, None)
            option = self.choose(env, obs)
            env.set_option(option)
            obs = env.current_observation()
            cur = OptionRecord(option, self.schedule)
            self.options.append(cur)
        cur.steps += 1
        return self.actors[cur.option]({k: v[None] for k, v in scale_obs(obs).items()})

    def choose(self, env, obs: dict[str, np.ndarray]) -> int:
        if self.schedule == "vision":
            return int(env.vision_guided_option())
        if self.schedule == "grasp":
            return GRASP
        avail = (available_options(obs["observation"], env.cfg.task, self.push_open)
                 if self.initiation_sets else None)
        return self.high.greedy(high_level_obs(scale_obs(obs)["observation"]), self.goal, avail)

    def end_trial(self, info: dict) -> None:
        """Close the last option with the trial's final step (the protocol has no such call;
        validation uses it to count the last option's sub-goal)."""
        if self.options:
            self.options[-1].reached = bool(info.get("perceived_success"))
            if self.measure is not None:
                self.options[-1].achieved = self.measure(None, None, info)
