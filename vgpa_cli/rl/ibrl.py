"""Reward fine-tuning that starts from imitation and should not erode it ("learning improves
on its teacher", docs/design.md): the push bench's `ibrl`, `rlpd` and `residual` arms, and
`vgpa-ibrl`'s push.

All three start from an imitation actor (DAgger's) and learn from the push's own sparse
reward with HER, as `PaesDDPG` does; they differ in how the start is kept:

- **IBRL** (Hu, Mirchandani & Sadigh, RSS 2024): the imitation actor is frozen and kept
  beside the RL actor. Both propose an action and the critic picks the one it values more
  (`ibrl_choice`) — when acting (the RL proposal with its exploration) and in the TD target
  (the RL target actor's proposal against the imitation actor's at s′). Where the RL actor
  is worse, the imitation action is what acts and what the target bootstraps from.
- **RLPD's recipe** (Ball, Smith, Kostrikov & Levine, ICML 2023): half of every batch from
  the expert's data (symmetric sampling), LayerNorm in the critic, an ensemble of critics
  whose target takes the minimum of a random pair (REDQ-style), and more gradient steps per
  environment step.
- **Residual** (Johannink et al. 2019): the imitation actor is frozen and the learnt part
  is a correction added to its action (`residual_action`), whose last layer starts at zero
  so the policy begins exactly as its start.

The critic is first fitted to the expert's own transitions (`methods.imitation.bc.
pretrain_critic`), so that RL starts from values that rate the imitated behaviour. What acts
at evaluation is deterministic: IBRL's greedy choice between the two actors, the residual's
sum, or the fine-tuned actor; no expert acts. The update is `rl.dpg.dpg_step` with the
fine-tuning's options, compiled; the acting rules stay in torch, beside the modules that act.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from torch import nn

from vgpa_cli.rl.asymmetric import AsymmetricPolicy
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.rl.fast import Net
from vgpa_cli.rl.rlpd import layer_norm_mlp

RESIDUAL_SCALE = 0.5
"""The residual's largest correction of an action component in [−1, 1]."""
ACTOR_LR = 1e-4
"""The actor's learning rate while fine-tuning (the critic keeps the run's): a tenth of
training from scratch, so that one noisy critic cannot carry the start away at once."""
CRITIC_WARMUP = 5000
"""Env steps of the fine-tuning run's own data the critic learns from before the actor
moves at all: the critic pretrained on the expert's transitions has never seen the
learner's states nor any other action, and an actor that climbs it at once follows its
errors (measured: IBRL's greedy push fell from 1.0 to 0.0–0.7 of pushes reaching the
sub-goal within 100 trials, RLPD's to 0.0)."""


# ---------------------------------------------------------------------------- pure rules
def ibrl_choice(q_il: th.Tensor, q_rl: th.Tensor, a_il: th.Tensor, a_rl: th.Tensor
                ) -> tuple[th.Tensor, th.Tensor]:
    """IBRL's pick between two proposals per row: the RL action where its value is strictly
    higher, else the imitation action. Values (n, 1), actions (n, act_dim); returns (the
    actions, a (n, 1) bool mask of rows where the imitation action won)."""
    il_wins = q_il >= q_rl
    return th.where(il_wins, a_il, a_rl), il_wins


def residual_action(base: th.Tensor, correction: th.Tensor,
                    scale: float = RESIDUAL_SCALE) -> th.Tensor:
    """Johannink et al.'s residual policy: the base action plus `scale` · the correction
    (itself in [−1, 1]), kept within the action limits [−1, 1]."""
    return th.clamp(base + scale * correction, -1.0, 1.0)


# ---------------------------------------------------------------------------- networks
class ResidualMu(nn.Module):
    """An actor head `residual_action(base(f), tanh(res(f)))`: `base` frozen (the imitation
    actor's head), `res` a fresh MLP whose last layer starts at zero."""

    def __init__(self, base: nn.Module, res: nn.Module) -> None:
        super().__init__()
        self.base = base
        for p in self.base.parameters():
            p.requires_grad_(False)
        self.res = res
        last = [m for m in res.modules() if isinstance(m, nn.Linear)][-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, features: th.Tensor) -> th.Tensor:
        with th.no_grad():
            a = self.base(features)
        return residual_action(a, th.tanh(self.res(features)))


class FineTunePolicy(AsymmetricPolicy):
    """`AsymmetricPolicy` whose critics may carry LayerNorm (RLPD); `n_critics` sets the
    ensemble (SB3's own argument)."""

    def __init__(self, *args: Any, layer_norm: bool = False, **kwargs: Any) -> None:
        self.layer_norm = layer_norm
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        critic = super().make_critic(features_extractor)
        if self.layer_norm:
            critic.q_networks = [layer_norm_mlp(q) for q in critic.q_networks]
            for i, q in enumerate(critic.q_networks):
                critic.add_module(f"qf{i}", q)
        return critic


# ---------------------------------------------------------------------------- the learner
class FineTuneDDPG(PaesDDPG):
    """`PaesDDPG` fine-tuning an imitation start.

    - `il_actor` (IBRL): the frozen imitation actor; acting and the TD target pick between
      its action and the RL actor's by the critic (`ibrl_choice`).
    - `demos` with `demo_batch` = half the batch (RLPD's symmetric sampling, `rl.dpg`'s
      batch mixing); the Q-filtered BC loss on them only with `bc`.
    - `n_critics` > 2 (RLPD): the target takes the minimum of a random pair (REDQ), the
      actor ascends the ensemble's mean.
    - the residual arm replaces the actor's head by `ResidualMu` (`start_from`).
    """

    def __init__(self, *args: Any, demo_batch: int = 64, bc: bool = False,
                 actor_lr: float = ACTOR_LR,
                 critic_warmup: int = CRITIC_WARMUP, action_l2: float = 0.0,
                 anchor: float = 0.0, **kwargs: Any) -> None:
        self.anchor = anchor
        """TD3+BC's λ (Fujimoto & Gu 2021): with λ > 0 the actor's loss is
        `anchor_loss` — the normalised value plus the distance to the start's action — so it
        moves from its start only where the critic's gain outweighs the distance; 0: the
        plain −Q."""
        self.start_actor: nn.Module | None = None
        self.action_l2 = action_l2
        """The actor's action penalty (`PaesDDPG`'s `ACTION_L2` from scratch; none here: the
        start's actions are the expert's, and a penalty pulling them toward 0 slows the
        push — a cost the sparse reward barely sees)."""
        self.il_actor: nn.Module | None = None
        self.bc = bc
        self.actor_lr = actor_lr
        self.critic_warmup = critic_warmup
        """The actor learns once `num_timesteps` reaches this (`CRITIC_WARMUP`)."""
        self.il_share = [0, 0]
        """(acting steps where IBRL chose the imitation action, acting steps)."""
        super().__init__(*args, **kwargs)
        self.demo_batch = int(demo_batch)
        self.uniform_warmup = False  # a fine-tuning run acts from its start at once

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "il_actor", "start_actor"]

    # ------------------------------------------------------------------ starts
    def start_from(self, actor_state: dict[str, th.Tensor], ibrl: bool = False,
                   residual: bool = False) -> None:
        """Load the imitation actor's weights into the actor and its target; keep a frozen
        copy for IBRL; or make the actor a residual on it."""
        self.actor.load_state_dict(actor_state)
        self.start_actor = copy.deepcopy(self.actor)
        for p in self.start_actor.parameters():
            p.requires_grad_(False)
        if ibrl:
            self.il_actor = copy.deepcopy(self.actor)
            for p in self.il_actor.parameters():
                p.requires_grad_(False)
        if residual:
            res = copy.deepcopy(self.actor.mu)
            for p in res.parameters():
                p.requires_grad_(True)
            self.actor.mu = ResidualMu(self.actor.mu, _without_tanh(res))
            self.actor.optimizer = self.actor.optimizer.__class__(
                [p for p in self.actor.parameters() if p.requires_grad],
                **self.actor.optimizer.defaults)
            self.policy.actor_target = copy.deepcopy(self.policy.actor)
            self._create_aliases()
        self.actor_target.load_state_dict(self.actor.state_dict())

    # ------------------------------------------------------------------ acting
    def q_value(self, obs: dict[str, th.Tensor], actions: th.Tensor,
                pessimistic: bool = False) -> th.Tensor:
        """The critics' value (n, 1) of `actions` at `obs`: their mean (what the actor
        ascends), or with `pessimistic` their minimum (what IBRL's choice compares: an
        action the critics disagree on is not taken for the best)."""
        q = th.cat(self.critic(obs, actions), dim=1)
        return q.min(dim=1, keepdim=True)[0] if pessimistic else q.mean(dim=1, keepdim=True)

    def _choose(self, obs, a_il: th.Tensor, a_rl: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return ibrl_choice(self.q_value(obs, a_il, pessimistic=True),
                           self.q_value(obs, a_rl, pessimistic=True), a_il, a_rl)

    def greedy(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """The deterministic policy that is evaluated: IBRL's choice between the actors, or
        the actor (a residual one included)."""
        with th.no_grad():
            a_rl = self.actor(obs)
            if self.il_actor is None:
                return a_rl
            return self._choose(obs, self.il_actor(obs), a_rl)[0]

    def actor_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
        return self.greedy(x).numpy().reshape(-1)

    def behaviour_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """PAES's exploring action of the RL actor; under IBRL the critic then picks between
        it and the imitation action."""
        if self.il_actor is None:
            return super().behaviour_action(obs)
        il = self.il_actor
        self.il_actor = None  # the RL actor's own exploring proposal
        try:
            a_rl = super().behaviour_action(obs)
        finally:
            self.il_actor = il
        with th.no_grad():
            x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
            a_il = il(x)
            r = th.as_tensor(a_rl, dtype=th.float32).reshape(1, -1)
            a, il_wins = self._choose(x, a_il, r)
        self.il_share[0] += int(il_wins.item())
        self.il_share[1] += 1
        return a.numpy().reshape(-1).astype(np.float32)

    # ------------------------------------------------------------------ learning
    def dpg_options(self, batch_size: int) -> dict:
        """IBRL's max over the two actors' proposals at s′, the ensemble's random-pair
        minimum, the actor on the ensemble's mean value, TD3+BC's anchor, a residual actor;
        the clipped value range and the action penalty as before."""
        opts = {**super().dpg_options(batch_size), "action_l2": self.action_l2, "q_pi": "mean",
                "pair": 2, "ibrl": self.il_actor is not None,
                "anchor": self.anchor if self.start_actor is not None else 0.0,
                "residual": RESIDUAL_SCALE if isinstance(self.actor.mu, ResidualMu) else 0.0,
                # the critic's warm-up: the actor waits (compiled again once it is over)
                "gated": self.num_timesteps < self.critic_warmup}
        if self.bc and opts.get("demo_rows"):  # the Q-filtered cloning on them too
            opts["bc"] = True
        return opts

    def dpg_nets(self) -> dict:
        nets = {}
        if self.il_actor is not None:
            nets["il"] = Net.of(self.il_actor.mu)
        if self.start_actor is not None and self.anchor > 0:
            nets["start"] = Net.of(self.start_actor.mu)
        return nets

    def update_hyper(self) -> dict:
        """The actor at its own learning rate, and only after the critic's warm-up."""
        for group in self.actor.optimizer.param_groups:
            group["lr"] = self.actor_lr
        return {**super().update_hyper(),
                "actor_learns": float(self.num_timesteps >= self.critic_warmup)}


def _without_tanh(mu: nn.Sequential) -> nn.Sequential:
    """An SB3 actor head without its final Tanh (the residual applies its own)."""
    layers = list(mu)
    if layers and isinstance(layers[-1], nn.Tanh):
        layers = layers[:-1]
    return nn.Sequential(*layers)
