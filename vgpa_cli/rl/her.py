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

A transition is one row of one array (`packed`: every observation key, then every next
observation key, the action, reward, done and timeout, `columns` saying where), and SB3's
own per-field arrays are views of its columns: SB3's `add`, `sample` and our save and load
work on them unchanged, and a batch is one gather of whole rows instead of eleven, handed
to the compiled update as it is (`rl.fast.unpack` slices it there).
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
        self.written = 0
        """Transitions ever added (a save writes only what changed since the last)."""
        self._pack()

    def add(self, *args: Any, **kwargs: Any) -> None:
        super().add(*args, **kwargs)
        self.written += 1

    def _pack(self) -> None:
        """One float32 row per transition; SB3's fields become views of its columns."""
        fields: list[tuple[tuple, int]] = []
        for group, arrays in (("obs", self.observations), ("next_obs", self.next_observations)):
            for key, arr in arrays.items():
                if arr.dtype != np.float32:
                    raise ValueError(f"HerBuffer packs float32 observations ({key}: {arr.dtype})")
                fields.append(((group, key), int(np.prod(arr.shape[2:]))))
        fields += [(("actions",), int(np.prod(self.actions.shape[2:]))), (("rewards",), 1),
                   (("dones",), 1), (("timeouts",), 1)]
        columns, start = [], 0
        for path, width in fields:
            columns.append((path, start, start + width))
            start += width
        self.columns = tuple(columns)
        self.packed = np.zeros((self.buffer_size, self.n_envs, start), np.float32)
        self._views()

    def _views(self) -> None:
        view = {path: self.packed[:, :, a:b] for path, a, b in self.columns}
        self.observations = {k: view[p] for p in view if p[0] == "obs" for k in [p[1]]}
        self.next_observations = {k: view[p] for p in view if p[0] == "next_obs" for k in [p[1]]}
        self.actions = view[("actions",)]
        self.rewards, self.dones, self.timeouts = (view[(f,)][..., 0] for f in
                                                   ("rewards", "dones", "timeouts"))

    def __getstate__(self) -> dict[str, Any]:
        """A copy keeps the rows; the field views are made again from them (`__setstate__`),
        the env is not copied (SB3's rule)."""
        state = {k: v for k, v in self.__dict__.items() if k not in (
            "observations", "next_observations", "actions", "rewards", "dones", "timeouts",
            "env")}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.env = None
        self._views()

    def column(self, path: tuple) -> slice:
        for p, a, b in self.columns:
            if p == path:
                return slice(a, b)
        raise KeyError(path)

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
        """n batches of `batch_size` rows, as `packed` rows (n, B, width) laid out by
        `columns` (the done column already done · (1 − timeout)), and `relabelled` (n, B)
        bool — in every batch the real rows first, then the relabelled ones, as SB3 orders
        them."""
        if self.n_envs != 1:
            raise ValueError("HerBuffer.sample_steps serves one env")
        n_virtual = int(self.her_ratio * batch_size)
        n_real = batch_size - n_virtual
        idx = self._valid(n * batch_size)  # row-major (n, B): each batch's real rows first
        rows = np.take(self.packed[:, 0], idx, axis=0).reshape(n, batch_size, -1)
        done, timeout = self.column(("dones",)), self.column(("timeouts",))
        rows[..., done] *= 1.0 - rows[..., timeout]
        if n_virtual:
            virt = idx.reshape(n, batch_size)[:, n_real:].reshape(-1)
            goals = self._future_goals(virt)
            tail = rows[:, n_real:]  # a view: the relabelled rows
            tail[..., self.column(("obs", "desired_goal"))] = goals.reshape(n, n_virtual, -1)
            tail[..., self.column(("next_obs", "desired_goal"))] = goals.reshape(n, n_virtual, -1)
            achieved = tail[..., self.column(("next_obs", "achieved_goal"))]
            tail[..., self.column(("rewards",))] = np.asarray(self.env.env_method(
                "compute_reward", achieved.reshape(n * n_virtual, -1), goals,
                [{}] * (n * n_virtual), indices=[0])[0], dtype=np.float32).reshape(
                    n, n_virtual, 1)
        relabelled = np.zeros((n, batch_size), bool)
        relabelled[:, n_real:] = True
        return {"packed": rows, "relabelled": relabelled}

    def _future_goals(self, idx: np.ndarray) -> np.ndarray:
        if self.goal_selection_strategy != GoalSelectionStrategy.FUTURE:
            raise ValueError("HerBuffer.sample_steps implements the `future` strategy")
        start = self.ep_start[idx, 0]
        length = self.ep_length[idx, 0]
        current = (idx - start) % self.buffer_size
        chosen = (self.rng.integers(current, length) + start) % self.buffer_size
        # whole rows, then the column: `take` on a strided column view copies all of it first
        rows = np.take(self.packed[:, 0], chosen, axis=0)
        return rows[:, self.column(("next_obs", "achieved_goal"))]
