"""A DDPG policy with one actor and one critic per option, picked by the goal's option one-hot.

`TrainConfig.low_actor = "per_option"` (an experiment; DESIGN §5 asks for one universal actor,
the default `shared`). Why it exists: with one actor for both options the learnt push moves
like the grasp — it rises straight into the target (docs/decisions.md, issue 5; see
`vgpa render --schedule vision`). Gating separates the two skills' weights while everything
else stays as it is: the same SB3 DDPG, the same HER buffer (each sample's desired goal
carries its option, also after relabelling), the same PAES (its guide is still "the actor
conditioned on stage g's goal", which now selects stage g's head), the same checkpoints.

The gate is the desired goal's option one-hot (first two entries, scale 1), read from the
flattened features of SB3's `CombinedExtractor`. Each head's output is multiplied by its 0/1
gate, so a sample trains only its own option's actor and critic.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim, get_flattened_obs_dim
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.td3.policies import Actor, MultiInputPolicy
from torch import nn

N_OPTIONS = 2


def gate_start(observation_space: spaces.Dict) -> int:
    """Where the desired goal begins in `CombinedExtractor`'s flattened features (it
    concatenates the Dict's sub-spaces in their order)."""
    start = 0
    for key, sub in observation_space.spaces.items():
        if key == "desired_goal":
            return start
        start += get_flattened_obs_dim(sub)
    raise ValueError("observation space has no 'desired_goal'")


def _gated(features: th.Tensor, gate: slice, heads: nn.ModuleList, x: th.Tensor) -> th.Tensor:
    w = features[:, gate]
    return sum(w[:, k:k + 1] * head(x) for k, head in enumerate(heads))


class OptionGatedActor(Actor):
    def __init__(self, *args: Any, gate: slice, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        action_dim = get_action_dim(self.action_space)
        del self.mu
        self.mus = nn.ModuleList(
            nn.Sequential(*create_mlp(self.features_dim, action_dim, self.net_arch,
                                      self.activation_fn, squash_output=True))
            for _ in range(N_OPTIONS))
        self.gate = gate

    def forward(self, obs: th.Tensor) -> th.Tensor:
        features = self.extract_features(obs, self.features_extractor)
        return _gated(features, self.gate, self.mus, features)


class OptionGatedCritic(ContinuousCritic):
    def __init__(self, *args: Any, gate: slice, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for idx in range(self.n_critics):  # the parent's single-option nets
            delattr(self, f"qf{idx}")
        self.q_networks = []
        action_dim = get_action_dim(self.action_space)
        dim = kwargs["features_dim"] + action_dim
        self.option_q = nn.ModuleList(
            nn.ModuleList(nn.Sequential(*create_mlp(dim, 1, kwargs["net_arch"],
                                                    kwargs.get("activation_fn", nn.ReLU)))
                          for _ in range(N_OPTIONS))
            for _ in range(self.n_critics))
        self.gate = gate

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        x = th.cat([features, actions], dim=1)
        return tuple(_gated(features, self.gate, heads, x) for heads in self.option_q)

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return _gated(features, self.gate, self.option_q[0], th.cat([features, actions], dim=1))


class OptionGatedPolicy(MultiInputPolicy):
    """TD3/DDPG's `MultiInputPolicy` with `OptionGatedActor` and `OptionGatedCritic`."""

    def __init__(self, observation_space: spaces.Dict, *args: Any, **kwargs: Any) -> None:
        start = gate_start(observation_space)
        self.gate = slice(start, start + N_OPTIONS)
        super().__init__(observation_space, *args, **kwargs)

    def make_actor(self, features_extractor=None) -> OptionGatedActor:
        kw = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return OptionGatedActor(**kw, gate=self.gate).to(self.device)

    def make_critic(self, features_extractor=None) -> OptionGatedCritic:
        kw = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return OptionGatedCritic(**kw, gate=self.gate).to(self.device)
