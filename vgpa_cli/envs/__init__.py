"""Gymnasium environments (the harvest env, the option env, rewards, observers, chaining);
importing this package registers `vgpa/StrawberryHarvest-v0`. Imports `policy/` (its
contract) and below."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "vgpa/StrawberryHarvest-v0"


def register() -> None:
    if ENV_ID not in gym.registry:
        # The env counts its own 200-step limit (as `truncated`), so no TimeLimit wrapper.
        gym.register(id=ENV_ID, entry_point="vgpa_cli.envs.harvest_env:StrawberryHarvestEnv")


register()
