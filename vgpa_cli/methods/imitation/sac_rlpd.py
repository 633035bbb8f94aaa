"""`sac-rlpd`: a sample-efficient push learner without demonstrations (issue 32's ladder).

Why this one. The ladder compares learners at an equal env-step budget: what a learner can
do with few env steps is the question (the paper's budget is 30,000 episodes, ours a sixth
of it), so the learner that should climb furthest per env step is one that takes many
well-conditioned gradient steps per transition. RLPD (Ball et al. 2023) is that recipe
for off-policy actor-critic: SAC with a high update-to-data ratio, a LayerNorm in every
critic layer (which bounds the critic's extrapolation, what makes many updates per step
stable rather than divergent) and an ensemble of critics whose target takes the minimum over
a random pair (REDQ's bias control). Its other half — every batch half from expert data — is
what this learner leaves out: no demonstrations, no scripted action; HER (`future`)
relabelling stands in for the expert's successes, the only source of positive reward a
reward-only learner has on a sparse sub-goal. SAC rather than DDPG: its entropy term keeps
exploring where PAES's schedule would collapse σ after a run of failures.

Departures from RLPD, for two shared cores: `CRITICS` critics (theirs: 10), `UPDATE_RATIO`
gradient steps per env step (theirs: 20), the bench's 64 × 64 nets (theirs: 256 × 256; the
other learners' size, so the ladder compares algorithms, not widths). Measured on the loaded
machine (December 2026, niced, HER's sampling included): an update of the ensemble took
46 ms at 64 × 64, 69 ms at 128 × 128 and 139 ms at 256 × 256, so at 4 updates per step
this learner costs about 3 min per 1,000 env steps, the `ddpg` arm (0.5) about 0.5 min; SB3's SAC actor maximises the minimum over the whole
ensemble (RLPD: the mean), which is more pessimistic. The actor reads only what the robot
perceives (`rl.asymmetric.ACTOR_KEYS`), the critics every key, as in `build_low`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.sac.policies import Actor, MultiInputPolicy

from vgpa_cli.methods.imitation.finetune import _layer_norm_mlp
from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.rl.asymmetric import ACTOR_KEYS, KeysExtractor

CRITICS = 5
"""The critic ensemble (RLPD: 10)."""
TARGET_PAIR = 2
"""The target's minimum is over this many critics drawn at random per update (RLPD, REDQ)."""
UPDATE_RATIO = 4.0
"""Gradient steps per env step (RLPD: 20; the `ddpg` arm: 0.5)."""
NET = (64, 64)


class EnsembleCritic(ContinuousCritic):
    """SB3's critic, LayerNorm after each hidden layer; with `pair` set (the target copy),
    its forward returns a random `pair` of the ensemble's values, so SAC's minimum over
    what it returns is RLPD's minimum over a random pair."""

    pair: int | None = None
    rng: np.random.Generator | None = None

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        qs = super().forward(obs, actions)
        if self.pair is None or self.pair >= len(qs):
            return qs
        assert self.rng is not None
        return tuple(qs[int(i)] for i in self.rng.choice(len(qs), self.pair, replace=False))


class RlpdPolicy(MultiInputPolicy):
    """SAC's dict-observation policy with a perception-only actor and LayerNorm critics."""

    def make_actor(self, features_extractor=None) -> Actor:
        kw = self._update_features_extractor(
            self.actor_kwargs, KeysExtractor(self.observation_space, ACTOR_KEYS))
        return Actor(**kw).to(self.device)

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        kw = self._update_features_extractor(self.critic_kwargs,
                                             KeysExtractor(self.observation_space))
        critic = EnsembleCritic(**kw)
        critic.q_networks = [_layer_norm_mlp(q) for q in critic.q_networks]
        for i, q in enumerate(critic.q_networks):
            critic.add_module(f"qf{i}", q)
        return critic.to(self.device)


def build_sac_rlpd(cfg: Any, vec_env) -> SAC:
    """SAC + HER with RLPD's critics (module doc) on the push's option env; the run's γ,
    buffer and warm-up, its `update_ratio` replaced by `UPDATE_RATIO`."""
    model = SAC(RlpdPolicy, vec_env, learning_rate=3e-4, buffer_size=cfg.low.buffer_size,
                learning_starts=cfg.low.learning_starts, batch_size=256, tau=0.005,
                gamma=cfg.low.gamma, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs=dict(n_sampled_goal=cfg.low.n_sampled_goal,
                                          goal_selection_strategy="future"),
                policy_kwargs=dict(net_arch=list(NET), n_critics=CRITICS,
                                   share_features_extractor=False),
                seed=cfg.seed, verbose=0, device="cpu")
    model.critic_target.pair = TARGET_PAIR
    model.critic_target.rng = np.random.default_rng(cfg.seed + 32)
    model.update_ratio = UPDATE_RATIO
    return sb3.silence(model)
