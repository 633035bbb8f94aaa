"""`vgpa-demo`: VGPA's low level learning also from demonstrations (Nair et al. 2018).

The named extension of DESIGN §5 — its own method and Table I row, never reported as `vgpa`.
Each option's DDPG gets a demonstration buffer of that option's steps from `vgpa demos` (the
privileged oracle's and the scripted controllers' trials on the training suite, observations as
the policy sees them). Every gradient step samples `demo_batch` of them into the batch:

- the critic learns from replay and demonstration transitions alike (the same TD target);
- the actor's loss is openai/baselines' HER-with-demonstrations loss,
  `prm · mean(−Q(s, π(s)))` over the batch `+ aux · Σ_demo 1[Q(s, a_demo) > Q(s, π(s))] ·
  ‖π(s) − a_demo‖²` — behaviour cloning kept only where the critic rates the demonstrated
  action above the policy's own (the Q-filter), so the policy may outgrow its teacher.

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
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from vgpa_cli.agents.paes import PaesDDPG
from vgpa_cli.errors import VgpaError

PRM_LOSS_WEIGHT = 0.001
"""Weight of the policy-gradient term (openai/baselines' `prm_loss_weight`)."""
AUX_LOSS_WEIGHT = 0.0078
"""Weight of the Q-filtered behaviour-cloning term (baselines' `aux_loss_weight`)."""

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


def demo_actor_loss(q_pi: th.Tensor, pi_demo: th.Tensor, a_demo: th.Tensor,
                    keep: th.Tensor) -> th.Tensor:
    """The actor's loss with demonstrations (Nair et al.; baselines' weights):
    `PRM · mean(−Q(s, π(s)))` over the whole batch `+ AUX · Σ_demo keep · ‖π(s) − a_demo‖²`,
    `keep` the Q-filter's 0/1 per demonstration sample (shape (n_demo, 1))."""
    bc = (keep * (pi_demo - a_demo).pow(2).sum(dim=1, keepdim=True)).sum()
    return PRM_LOSS_WEIGHT * (-q_pi).mean() + AUX_LOSS_WEIGHT * bc


class DemoDDPG(PaesDDPG):
    """`PaesDDPG` whose updates also learn from a `DemoBuffer` (see the module doc)."""

    def __init__(self, *args: Any, demo_batch: int = 64, **kwargs: Any) -> None:
        self.demo_batch = int(demo_batch)
        self.demos: DemoBuffer | None = None
        self.demo_rng = np.random.default_rng(0)
        self.bc_stats = [0.0, 0]
        """(Q-filter keep share summed, updates) since the loop last read them."""
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # the demonstrations are the run's file, loaded again on resume
        return [*super()._excluded_save_params(), "demos"]

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if self.demos is None:
            return super().train(gradient_steps, batch_size)
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        n_demo = min(self.demo_batch, batch_size - 1)
        for _ in range(gradient_steps):
            self._n_updates += 1
            rb = self.replay_buffer.sample(batch_size - n_demo,  # type: ignore[union-attr]
                                           env=self._vec_normalize_env)
            demo = self.demos.sample(n_demo, self.demo_rng)
            obs = {k: th.cat([rb.observations[k], demo.observations[k]]) for k in KEYS}
            nxt = {k: th.cat([rb.next_observations[k], demo.next_observations[k]])
                   for k in KEYS}
            actions = th.cat([rb.actions, demo.actions])
            rewards = th.cat([rb.rewards, demo.rewards])
            dones = th.cat([rb.dones, demo.dones])
            with th.no_grad():
                next_q = th.cat(self.critic_target(nxt, self.actor_target(nxt)), dim=1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                target = rewards + (1 - dones) * self.gamma * next_q
            critic_loss = sum(F.mse_loss(q, target) for q in self.critic(obs, actions))
            self.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[union-attr]
            self.critic.optimizer.step()

            pi = self.actor(obs)
            q_pi = self.critic.q1_forward(obs, pi)
            d = slice(len(actions) - n_demo, len(actions))
            with th.no_grad():  # the Q-filter: clone only where the demo beats the policy
                keep = (self.critic.q1_forward({k: v[d] for k, v in obs.items()}, actions[d])
                        > q_pi[d]).float()
            actor_loss = demo_actor_loss(q_pi, pi[d], actions[d], keep)
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            self.bc_stats[0] += float(keep.mean())
            self.bc_stats[1] += 1
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        return None
