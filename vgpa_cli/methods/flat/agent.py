"""The flat baseline: one DDPG+HER policy for the whole harvest, no options, no hierarchy —
the comparison the paper names as future work.

The policy sees the same observation as VGPA's low level and is asked the grasp goal
(`p_ee − p_target = 0` with the target in place, tilt ≤ 10°: Eqs. 9–10) from the first step,
so it must learn the push inside one goal-conditioned policy. Its actor reads only what the
robot perceives (`rl.asymmetric`), as VGPA's do. It is the same SB3 class as VGPA's low level with PAES off
(the policy plus N(0, σ²), SB3's uniform warm-up before `learning_starts`), so the two differ
only in the hierarchy. One trial is one HER episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from vgpa_cli.rl.her import HerBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from vgpa_cli.rl.asymmetric import AsymmetricPolicy
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.rl.sb3_adapter import batch, load_actor, silence
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv


def build_flat(env: StrawberryHarvestEnv, *, lr: float, buffer_size: int,
               learning_starts: int, batch_size: int, tau: float, gamma: float,
               net: tuple[int, ...], n_sampled_goal: int, sigma: float, seed: int
               ) -> tuple[PaesDDPG, DummyVecEnv]:
    """The flat DDPG+HER model on `env` (plain Gaussian exploration of scale `sigma`)."""
    vec_env = DummyVecEnv([lambda: env])
    model = PaesDDPG(
        AsymmetricPolicy, vec_env, learning_rate=lr, buffer_size=buffer_size,
        learning_starts=learning_starts, batch_size=batch_size, tau=tau, gamma=gamma,
        train_freq=1, gradient_steps=1, replay_buffer_class=HerBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=n_sampled_goal,
                                  goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=list(net)), seed=seed, verbose=0, device="cpu",
        stage=R.GRASP, paes=False, schedule=None,
        plain_sigma=sigma, explore_seed=seed + 1)
    return silence(model), vec_env  # type: ignore[return-value]


@dataclass
class FlatController:
    """Greedy flat policy in the evaluation protocol: the actor on every step, always the
    grasp goal."""

    model: PaesDDPG
    name: str = "flat"

    def begin_trial(self, env) -> None:
        if env.option != R.GRASP:
            env.set_option(R.GRASP)

    def act(self, env, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.model.actor_action(batch(obs))


def load_flat_controller(record: Any) -> FlatController:
    """The greedy flat policy of a run's last checkpoint (`vgpa eval --run RUN_ID`): the actor
    only, without HER's buffer (as VGPA's loader does)."""
    from vgpa_cli.errors import VgpaError

    path = Path(record.run_dir) / "checkpoint" / "low_model.zip"
    if not path.is_file():
        raise VgpaError(f"run {record.id} has no checkpoint at {path} (no epoch finished)")
    return FlatController(load_actor(PaesDDPG, path), name=record.method)  # type: ignore[arg-type]
