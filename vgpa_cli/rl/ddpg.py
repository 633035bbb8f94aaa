"""DDPG + HER + PAES: the paper's low-level learner (Sec. III; docs/design.md §5), one model per option.

`PaesDDPG` is SB3's DDPG with two things of its own:

- **its behaviour policy** is PAES for its `stage` (`rl.paes`, Eqs. 4–6), or with
  `paes=False` the current policy plus a fixed Gaussian (the `no-paes` ablation).
  `_sample_action` is overridden, SB3's uniform warm-up before `learning_starts` kept; the
  buffer action is the behaviour action (the action space is already [−1, 1]). The loop
  sets `schedule` after each epoch and hands the model its guide (`guide_actor`).
- **its update** is the HER paper's DDPG (openai/baselines `her`), compiled (`rl.dpg`,
  `rl.fast`): the critic's target clipped to the value range of 0/−1 rewards,
  [−1/(1 − γ), 0], and an L2 penalty on the actor's actions (`ACTION_L2`) beside −Q —
  without it the probe's push actor went bang-bang (every action at ±1) on a critic that
  was still flat. Every gradient step of a call is sampled at once from its `rl.her.HerBuffer`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG

from vgpa_cli.rl.dpg import CompiledDPG
from vgpa_cli.rl.paes import GUIDE, POLICY, UNIFORM, PaesSchedule, paes_action

ACTION_L2 = 1.0
"""The actor's L2 penalty on its actions in [−1, 1] (openai/baselines HER's `action_l2`)."""


class PaesDDPG(CompiledDPG, DDPG):
    """DDPG whose behaviour policy is PAES for its `stage` (module doc).

    `schedule` holds every stage's α, σ, γ (the loop updates it after each epoch);
    `guide_actor` is the guiding policy π_g for this stage (a function of one observation,
    set by the loop; None: no guide, γ falls to the policy).
    """

    def __init__(self, *args: Any, stage: int = 0, paes: bool = True,
                 schedule: PaesSchedule | None = None, kappa: float = 0.5,
                 plain_sigma: float = 0.2, explore_seed: int = 0, **kwargs: Any) -> None:
        self.stage = int(stage)
        self.paes = paes
        self.schedule = schedule
        self.kappa = kappa
        self.plain_sigma = plain_sigma
        self.explore_rng = np.random.default_rng(explore_seed)
        self.mode_counts = {UNIFORM: 0, GUIDE: 0, POLICY: 0}
        self.guide_actor: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None
        self.uniform_warmup = True
        """SB3's uniform actions before `learning_starts` (a fine-tuning start acts at once)."""
        self.update_key: np.ndarray | None = None
        """The compiled update's PRNG state (saved with the model, for resume)."""
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # the guide is the loop's to set (another model's actor, or a snapshot it saves)
        return [*super()._excluded_save_params(), "guide_actor"]

    # ------------------------------------------------------------------ learning
    def dpg_options(self, batch_size: int) -> dict:
        return {**super().dpg_options(batch_size), "action_l2": ACTION_L2}

    # ------------------------------------------------------------------ acting
    def _sample_action(self, learning_starts: int, action_noise: Any = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if self.uniform_warmup and self.num_timesteps < learning_starts:  # SB3's warm-up
            unscaled = np.array([self.action_space.sample() for _ in range(n_envs)])
            scaled = self.policy.scale_action(unscaled)
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            obs = self._last_obs
            scaled = np.stack([self.behaviour_action({k: v[i:i + 1] for k, v in obs.items()})
                               for i in range(n_envs)])
        return self.policy.unscale_action(scaled), scaled

    def actor_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The deterministic actor on one observation (leading axis 1), in [−1, 1].

        The actor's own forward pass, not `predict()`: SB3's input checks and conversions
        cost ~10× the 2-layer MLP (measured 5 ms a call on the loaded machine). The action
        space is [−1, 1], so the actor's tanh output is already the env action.
        """
        with th.no_grad():
            x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
            return self.actor(x).numpy().reshape(-1)

    def behaviour_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """One exploratory action for one observation (leading axis 1), in [−1, 1]."""
        current = self.actor_action(obs)
        if not self.paes or self.schedule is None:
            a = current + self.explore_rng.normal(0.0, self.plain_sigma, size=current.shape)
            self.mode_counts[POLICY] += 1
            return np.clip(a, -1.0, 1.0).astype(np.float32)
        j, sch = self.stage, self.schedule
        guide = ((lambda: self.guide_actor(obs))  # noqa: E731
                 if self.guide_actor is not None and sch.guide[j] is not None else None)
        a, mode = paes_action(self.explore_rng, current, guide, alpha=sch.alpha[j],
                              gamma=sch.gamma[j], sigma=sch.sigma[j], kappa=self.kappa)
        self.mode_counts[mode] += 1
        return a
