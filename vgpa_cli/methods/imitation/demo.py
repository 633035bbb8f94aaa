"""`vgpa-demo`: VGPA's low level learning also from demonstrations (Nair et al. 2018).

The named extension of docs/design.md §5 — its own method and Table I row, never reported as `vgpa`.
Each option's DDPG gets a demonstration buffer of that option's steps from `vgpa demos` (the
privileged oracle's and the scripted controllers' trials on the training suite, observations as
the policy sees them). Every gradient step samples `low.demo_batch` of them into the batch:

- the critic learns from replay and demonstration transitions alike (the same TD target);
- the actor's loss is openai/baselines' HER-with-demonstrations loss,
  `prm · (mean(−Q(s, π(s))) + action penalty)` over the batch `+ aux · Σ_demo 1[Q(s, a_demo)
  > Q(s, π(s))] · ‖π(s) − a_demo‖²` — behaviour cloning kept only where the critic rates the
  demonstrated action above the policy's own (the Q-filter), so the policy may outgrow its
  teacher. Everything else is `PaesDDPG`'s update (the clipped target); the whole step is
  `rl.dpg.dpg_step` with `demo_rows` and `bc` set, compiled.

Demonstration rewards are the env's Eqs. 8–10 on the recorded goals (`compute_reward`); a
demonstration step is never terminal (the option's segment ends by truncation, as an option
episode does). At evaluation the policy acts alone: no demonstration and no scripted action.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from vgpa_cli.errors import VgpaError
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.rl.dpg import AUX_LOSS_WEIGHT, PRM_LOSS_WEIGHT

KEYS = ("observation", "achieved_goal", "desired_goal")


@dataclass
class DemoBuffer:
    """One option's demonstration transitions, scaled as the networks see them."""

    obs: dict[str, np.ndarray]
    next_obs: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    def sample_steps(self, n: int, rows: int, rng: np.random.Generator) -> dict[str, Any]:
        """n batches of `rows` demonstration transitions as numpy arrays (leading axis n),
        shaped as `rl.her.HerBuffer.sample_steps` gives them; never terminal."""
        i = rng.integers(0, len(self), size=(n, rows))
        return {"obs": {k: v[i] for k, v in self.obs.items()},
                "next_obs": {k: v[i] for k, v in self.next_obs.items()},
                "actions": self.actions[i], "rewards": self.rewards[i][..., None],
                "dones": np.zeros((n, rows, 1), np.float32)}

    def sample(self, n: int, rng: np.random.Generator) -> DictReplayBufferSamples:
        i = rng.integers(0, len(self), size=n)
        t = lambda a: th.as_tensor(a[i], dtype=th.float32)  # noqa: E731
        return DictReplayBufferSamples(
            observations={k: t(v) for k, v in self.obs.items()}, actions=t(self.actions),
            next_observations={k: t(v) for k, v in self.next_obs.items()},
            dones=th.zeros((n, 1)), rewards=t(self.rewards)[:, None])


def load_demo_buffers(path: str | Path, options: tuple[int, ...], compute_reward,
                      scale, layout: dict[str, slice]) -> dict[int, DemoBuffer]:
    """Per option, the demonstration steps of the harvested trials of the `vgpa demos` file
    at `path` (its recorded observation layout must be this build's), scaled by `scale`,
    with their rewards (`compute_reward`: the harvest env's, on the recorded goals)."""
    p = Path(path)
    if not p.is_file():
        raise VgpaError(f"demonstrations not found: {p} (write them with `vgpa demos`)")
    with np.load(p) as z:
        meta = json.loads(str(z["meta"]))
        want = {k: [v.start, v.stop] for k, v in layout.items()}
        if meta.get("obs_layout") != want:
            raise VgpaError(f"{p}: recorded with another observation layout; record the "
                            "demonstrations again with this build (`vgpa demos`)")
        if "next_observation" not in z.files:
            raise VgpaError(f"{p}: no next observations (an older demonstrations file)")
        data = {k: z[k] for k in z.files}
    good = data["trial_success"][data["trial"]]  # only harvested trials demonstrate
    out: dict[int, DemoBuffer] = {}
    for option in options:
        sel = (data["option"] == option) & good
        if not sel.any():
            raise VgpaError(f"{p}: no demonstration steps of option {option}")
        obs = scale({k: data[k][sel] for k in KEYS})
        nxt = scale({"observation": data["next_observation"][sel],
                     "achieved_goal": data["next_achieved_goal"][sel],
                     "desired_goal": data["desired_goal"][sel]})
        rewards = np.asarray(compute_reward(data["next_achieved_goal"][sel],
                                            data["desired_goal"][sel], {}), dtype=np.float32)
        out[option] = DemoBuffer(obs, nxt, data["action"][sel].astype(np.float32), rewards)
    return out


def demo_actor_loss(rl: th.Tensor, pi_demo: th.Tensor, a_demo: th.Tensor,
                    keep: th.Tensor) -> th.Tensor:
    """The actor's loss with demonstrations (Nair et al.; baselines' weights):
    `PRM · rl + AUX · Σ_demo keep · ‖π(s) − a_demo‖²`, `rl` the RL part over the whole batch
    (mean −Q(s, π(s)) plus the action penalty), `keep` the Q-filter's 0/1 per demonstration
    sample (shape (n_demo, 1))."""
    bc = (keep * (pi_demo - a_demo).pow(2).sum(dim=1, keepdim=True)).sum()
    return PRM_LOSS_WEIGHT * rl + AUX_LOSS_WEIGHT * bc


class DemoDDPG(PaesDDPG):
    """`PaesDDPG` whose updates also learn from a `DemoBuffer` (see the module doc)."""

    def __init__(self, *args: Any, demo_batch: int = 64, **kwargs: Any) -> None:
        self.demo_batch = int(demo_batch)
        self.demos: DemoBuffer | None = None
        self.demo_rng = np.random.default_rng(0)
        self.bc_stats = [0.0, 0]
        """(Q-filter keep share summed, updates) since the loop last read them."""
        super().__init__(*args, **kwargs)

    def dpg_options(self, batch_size: int) -> dict:
        """Baselines' loss with demonstrations: PRM · (the RL part) + AUX · the Q-filtered
        behaviour cloning on the batch's demonstration rows (its last `demo_batch`)."""
        opts = super().dpg_options(batch_size)
        return {**opts, "bc": True} if opts.get("demo_rows") else opts

    def after_update(self, metrics: dict[str, float]) -> None:
        super().after_update(metrics)
        if self.demos is not None and metrics.get("actor_steps"):
            self.bc_stats[0] += metrics["bc_keep"]
            self.bc_stats[1] += int(metrics["actor_steps"])
