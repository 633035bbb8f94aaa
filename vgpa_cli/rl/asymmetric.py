"""An asymmetric actor-critic for DDPG + HER: the actor sees only what the robot perceives.

The env's observation dict has three keys. `observation` is built from perception and the cup's
own pose only; `desired_goal` is the goal asked for; `achieved_goal` is measured in the true
world, because rewards, HER's relabelling and the critic judge what physically happened
(docs/design.md §5). SB3's `MultiInputPolicy` would feed all three to the actor, so under camera
perception the actor would still read the true `p_ee − p_target`. `AsymmetricPolicy` gives
the actor (and its target) a features extractor over `ACTOR_KEYS` only, and the critic one
over every key.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.td3.policies import Actor, MultiInputPolicy

ACTOR_KEYS = ("observation", "desired_goal")
"""What the actor reads: the perceived world with the cup's own pose, and the goal."""


class KeysExtractor(BaseFeaturesExtractor):
    """Flattens and concatenates the chosen keys of a Dict observation, in the given order."""

    def __init__(self, observation_space: spaces.Dict, keys: Sequence[str] | None = None):
        keys = tuple(keys or observation_space.spaces)
        dim = sum(get_flattened_obs_dim(observation_space[k]) for k in keys)
        super().__init__(observation_space, features_dim=dim)
        self.keys = keys

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat([th.flatten(observations[k], start_dim=1) for k in self.keys], dim=1)


class AsymmetricPolicy(MultiInputPolicy):
    """TD3/DDPG's `MultiInputPolicy` with a perception-only actor and a full-state critic."""

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        kw = self._update_features_extractor(
            self.actor_kwargs, KeysExtractor(self.observation_space, ACTOR_KEYS))
        return Actor(**kw).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None
                    ) -> ContinuousCritic:
        kw = self._update_features_extractor(self.critic_kwargs,
                                             KeysExtractor(self.observation_space))
        return ContinuousCritic(**kw).to(self.device)
