"""SB3's HER buffer, sampled for many gradient steps in one call, each row knowing what it is.

`HerReplayBuffer.sample` draws one batch per call and pays, at every call, a scan of its
whole capacity for the valid transitions (1e6 slots here), one `compute_reward` call and a
torch copy per field: 11 % of a push training's time went there (issue 36's profile).
`HerBuffer.sample_steps` draws the batches of n gradient steps at once with the same rules
(`future` goals from the rest of the transition's own episode, rewards recomputed on the
next achieved goal, done = done · (1 − timeout), ⌊her_ratio · B⌋ relabelled rows per batch
placed after the real ones, as SB3 2.9 places them), as numpy arrays of shape (n, B, ...),
and says of every row whether it was relabelled (`relabelled`), so that nothing downstream
infers it from a row's position.

Its draws come from the buffer's own generator (`rng`, seeded by the learner and saved
with the buffer), not NumPy's global one. While the buffer has not wrapped, the valid
transitions are exactly those before the running episode's start, so no scan is needed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.her.goal_selection_strategy import KEY_TO_GOAL_STRATEGY, GoalSelectionStrategy


class HerBuffer(HerReplayBuffer):
    """`HerReplayBuffer` with `sample_steps` (module doc)."""

    def __init__(self, buffer_size: int, observation_space, action_space, env, device="auto",
                 n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, n_sampled_goal: int = 4,
                 goal_selection_strategy: GoalSelectionStrategy | str = "future",
                 copy_info_dict: bool = False) -> None:
        # SB3's own __init__ but for one line: it fills `infos` with a dict per slot (10⁶
        # dicts: 7 % of a ladder run went there) even when `copy_info_dict` never reads them
        DictReplayBuffer.__init__(self, buffer_size, observation_space, action_space,
                                  device=device, n_envs=n_envs,
                                  optimize_memory_usage=optimize_memory_usage,
                                  handle_timeout_termination=handle_timeout_termination)
        self.env = env
        self.copy_info_dict = copy_info_dict
        self.goal_selection_strategy = (KEY_TO_GOAL_STRATEGY[goal_selection_strategy.lower()]
                                        if isinstance(goal_selection_strategy, str)
                                        else goal_selection_strategy)
        self.n_sampled_goal = n_sampled_goal
        self.her_ratio = 1 - (1.0 / (self.n_sampled_goal + 1))
        self.infos = (np.array([[{} for _ in range(n_envs)] for _ in range(self.buffer_size)])
                      if copy_info_dict else None)
        self.ep_start = np.zeros((self.buffer_size, self.n_envs), dtype=np.int64)
        self.ep_length = np.zeros((self.buffer_size, self.n_envs), dtype=np.int64)
        self._current_ep_start = np.zeros(self.n_envs, dtype=np.int64)
        self.rng = np.random.default_rng(0)

    def seed(self, seed: int) -> None:
        self.rng = np.random.default_rng(int(seed))

    def _valid(self, size: int) -> np.ndarray:
        if not self.full:  # every finished episode lies in [0, the running episode's start)
            hi = int(self._current_ep_start[0])
            if hi <= 0:
                raise RuntimeError("Unable to sample before the end of the first episode.")
            return self.rng.integers(0, hi, size=size)
        valid = np.flatnonzero(self.ep_length[:, 0] > 0)
        if not len(valid):
            raise RuntimeError("Unable to sample before the end of the first episode.")
        return valid[self.rng.integers(0, len(valid), size=size)]

    def sample_steps(self, n: int, batch_size: int) -> dict[str, Any]:
        """n batches of `batch_size` rows: `obs` and `next_obs` (dicts of (n, B, d)),
        `actions` (n, B, A), `rewards` and `dones` (n, B, 1), `relabelled` (n, B) bool —
        in every batch the real rows first, then the relabelled ones, as SB3 orders them."""
        if self.n_envs != 1:
            raise ValueError("HerBuffer.sample_steps serves one env")
        n_virtual = int(self.her_ratio * batch_size)
        n_real = batch_size - n_virtual
        idx = self._valid(n * batch_size).reshape(n, batch_size)
        real, virt = idx[:, :n_real].reshape(-1), idx[:, n_real:].reshape(-1)
        order = np.concatenate([real, virt])
        obs = {k: v[order, 0] for k, v in self.observations.items()}
        nxt = {k: v[order, 0] for k, v in self.next_observations.items()}
        rewards = self.rewards[order, 0].astype(np.float32)
        if len(virt):
            goals = self._future_goals(virt)
            obs["desired_goal"][len(real):] = goals
            nxt["desired_goal"][len(real):] = goals
            rewards[len(real):] = np.asarray(self.env.env_method(
                "compute_reward", nxt["achieved_goal"][len(real):], goals,
                [{}] * len(virt), indices=[0])[0], dtype=np.float32)
        dones = (self.dones[order, 0] * (1.0 - self.timeouts[order, 0])).astype(np.float32)

        def steps(x: np.ndarray) -> np.ndarray:  # rows back to (n, B): real, then relabelled
            head = x[:len(real)].reshape(n, n_real, *x.shape[1:])
            tail = x[len(real):].reshape(n, n_virtual, *x.shape[1:])
            return np.concatenate([head, tail], axis=1)

        relabelled = np.zeros((n, batch_size), bool)
        relabelled[:, n_real:] = True
        return {"obs": {k: steps(v.astype(np.float32, copy=False)) for k, v in obs.items()},
                "next_obs": {k: steps(v.astype(np.float32, copy=False)) for k, v in nxt.items()},
                "actions": steps(self.actions[order, 0].astype(np.float32, copy=False)),
                "rewards": steps(rewards)[..., None], "dones": steps(dones)[..., None],
                "relabelled": relabelled}

    def _future_goals(self, idx: np.ndarray) -> np.ndarray:
        if self.goal_selection_strategy != GoalSelectionStrategy.FUTURE:
            raise ValueError("HerBuffer.sample_steps implements the `future` strategy")
        start = self.ep_start[idx, 0]
        length = self.ep_length[idx, 0]
        current = (idx - start) % self.buffer_size
        chosen = (self.rng.integers(current, length) + start) % self.buffer_size
        return self.next_observations["achieved_goal"][chosen, 0]
