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
other learners' size, so the ladder compares algorithms, not widths); SB3's SAC actor
maximises the minimum over the whole ensemble (RLPD: the mean), which is more pessimistic.
The actor reads only what the robot perceives (`rl.asymmetric.ACTOR_KEYS`), the critics
every key, as in `build_low`. The update is SAC's compiled one (`rl.sac.CompiledSAC`): the
five critics are one stacked product, and the target's random pair a draw of the update's
own key (issue 31 measured the eager ensemble at 46 ms an update at 64 × 64, loaded).
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.sac.policies import Actor, MultiInputPolicy
from torch import nn

from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.rl.asymmetric import ACTOR_KEYS, KeysExtractor
from vgpa_cli.rl.her import HerBuffer
from vgpa_cli.rl.sac import CompiledSAC

CRITICS = 5
"""The critic ensemble (RLPD: 10)."""
TARGET_PAIR = 2
"""The target's minimum is over this many critics drawn at random per update (RLPD, REDQ)."""
UPDATE_RATIO = 4.0
"""Gradient steps per env step (RLPD: 20; the `ddpg` arm: 0.5)."""
NET = (64, 64)


def layer_norm_mlp(q: nn.Sequential) -> nn.Sequential:
    """The same MLP with a LayerNorm after each hidden Linear (RLPD's critic)."""
    layers: list[nn.Module] = []
    linears = [m for m in q if isinstance(m, nn.Linear)]
    for m in q:
        layers.append(m)
        if isinstance(m, nn.Linear) and m is not linears[-1]:
            layers.append(nn.LayerNorm(m.out_features))
    return nn.Sequential(*layers)


class RlpdPolicy(MultiInputPolicy):
    """SAC's dict-observation policy with a perception-only actor and LayerNorm critics."""

    def make_actor(self, features_extractor=None) -> Actor:
        kw = self._update_features_extractor(
            self.actor_kwargs, KeysExtractor(self.observation_space, ACTOR_KEYS))
        return Actor(**kw).to(self.device)

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        kw = self._update_features_extractor(self.critic_kwargs,
                                             KeysExtractor(self.observation_space))
        critic = ContinuousCritic(**kw)
        critic.q_networks = [layer_norm_mlp(q) for q in critic.q_networks]
        for i, q in enumerate(critic.q_networks):
            critic.add_module(f"qf{i}", q)
        return critic.to(self.device)


def build_sac_rlpd(cfg: Any, vec_env) -> CompiledSAC:
    """SAC + HER with RLPD's critics (module doc) on the push's option env; the run's γ,
    buffer and warm-up, its `update_ratio` replaced by `UPDATE_RATIO`."""
    model = CompiledSAC(RlpdPolicy, vec_env, learning_rate=3e-4, buffer_size=cfg.low.buffer_size,
                learning_starts=cfg.low.learning_starts, batch_size=256, tau=0.005,
                gamma=cfg.low.gamma, replay_buffer_class=HerBuffer,
                replay_buffer_kwargs=dict(n_sampled_goal=cfg.low.n_sampled_goal,
                                          goal_selection_strategy="future"),
                policy_kwargs=dict(net_arch=list(NET), n_critics=CRITICS,
                                   share_features_extractor=False),
                seed=cfg.seed, verbose=0, device="cpu")
    model.target_pair = TARGET_PAIR
    model.update_ratio = UPDATE_RATIO
    return sb3.silence(model)
