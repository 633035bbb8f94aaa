"""The low level's view of the harvest: one option execution is one episode, and one policy
per option sees it.

`OptionEnv` wraps `StrawberryHarvestEnv`. Its `reset` begins an option on the world as it is
(a new trial only when asked or when the last one has ended), so HER relabels within one push
or one grasp and the world persists across the options of a trial. An option episode ends

- `terminated` when the harvest succeeded (the world has nothing left to do), and
- `truncated` when the option's sub-goal is reached *as perceived* (the test the robot can
  make, and the one evaluation ends an option on), its step cap runs out, or the trial ended
  any other way (failure or the 200-step limit).

Why a reached sub-goal is a truncation, not a termination: HER keeps the real `done` for its
relabelled goals, and a push that reached *its* band says nothing about a relabelled band, so
those samples must bootstrap. And a failure (damage, a swallowed obstacle) must not look like a
terminal state: with −1 per step a terminal would be worth more than carrying on.

On its own (`option=None` at reset) an option episode takes the vision-guided option, so plain
SB3 `learn()` runs on it as a flat option-chaining env — the throughput baseline.

Its observations are scaled for the networks (`scale_obs`); `compute_reward` undoes the goal
scale, so HER's rewards are exactly Eqs. 8–10 of the env. Who sees what: the achieved goal is
the true world's (rewards, HER and the critic judge what physically happened); the actor and
the high level read only `observation` — the perceived fruit and the cup's own pose — and the
desired goal (`rl.asymmetric`, `high_level_obs`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.policy.observation import scale_obs, unscale_goal


class OptionEnv(gym.Env):
    """Option executions of `vgpa/StrawberryHarvest-v0` as episodes (see the module doc)."""

    metadata = {"render_modes": []}

    def __init__(self, base: StrawberryHarvestEnv, push_cap: int = 60,
                 grasp_cap: int = 120) -> None:
        super().__init__()
        self.base = base
        self.caps = {R.PUSH: int(push_cap), R.GRASP: int(grasp_cap)}
        self.observation_space = base.observation_space
        self.action_space = base.action_space
        self.option_steps = 0
        self.trial_over = True
        self.last_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """options: `option` (0/1; None → the vision-guided one), `new_trial` (bool),
        `scenario` (passed to the harvest env when a trial starts)."""
        options = options or {}
        if seed is not None:
            super().reset(seed=seed)
        if options.get("new_trial") or self.trial_over:
            self.new_trial(seed=seed, scenario=options.get("scenario"))
        return self.begin_option(options.get("option")), {}

    def step(self, action):
        obs, reward, term, trunc, info = self.base.step(action)
        obs = scale_obs(obs)
        self.option_steps += 1
        self.trial_over = bool(term or trunc)
        harvested = bool(info["harvest_success"])
        capped = self.option_steps >= self.caps[self.base.option]
        terminated = harvested
        truncated = not terminated and bool(info["perceived_success"] or capped
                                            or self.trial_over)
        info = dict(info, trial_over=self.trial_over, option_capped=capped)
        self.last_info = info
        return obs, reward, terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.base.compute_reward(unscale_goal(achieved_goal), unscale_goal(desired_goal),
                                        info)

    def close(self) -> None:
        self.base.close()

    # ------------------------------------------------------------------ the hierarchy's calls
    def new_trial(self, seed: int | None = None, scenario: Any = None,
                  **start: Any) -> dict[str, np.ndarray]:
        """A fresh trial on `scenario`; `start` (a curriculum's `snapshot`, say) goes to the
        harvest env's reset options."""
        opts: dict[str, Any] = {"option": "grasp", **start}
        if scenario is not None:
            opts["scenario"] = scenario
        obs, _ = self.base.reset(seed=seed, options=opts)
        self.trial_over = False
        self.option_steps = 0
        return scale_obs(obs)

    def begin_option(self, option: int | None) -> dict[str, np.ndarray]:
        """Start an option on the world as it is; returns the observation for it."""
        if option is None:
            option = self.base.vision_guided_option()
        self.base.set_option(int(option))
        self.option_steps = 0
        return scale_obs(self.base.current_observation())
