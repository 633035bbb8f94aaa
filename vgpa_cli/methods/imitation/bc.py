"""Demonstrations that start a learner (DESIGN §5): behaviour cloning, DAgger, critic
pretraining — for the named demonstration methods only, never `vgpa`.

- **Behaviour cloning** (`bc_fit`): a low-level model's actor regresses the expert's action
  on the expert-labelled states (mean squared error on the tanh output, Adam), its target
  copied after. The actor reads what it always reads (the scaled perceived observation and
  the desired goal: `rl.asymmetric`), so nothing of the true world leaks into it.
- **DAgger** (Ross et al. 2011; `Dagger`): roll the option out with the current learner
  (in iteration i a step is the expert's with probability β_i = β0^i, else the learner's),
  ask the expert at *every* visited state of that option, aggregate the labels, refit. The
  expert can be asked anywhere because it is reactive (`teachers.experts`: the scripted push
  and swallow replanned from the current observation at every step).
- **Critic pretraining** (`pretrain_critic`): policy evaluation of the cloned actor on the
  demonstration transitions (the clipped TD target of `PaesDDPG.train`, the actor fixed), so
  that RL fine-tuning begins with a critic that rates the demonstrated behaviour (DDPGfD,
  Vecerik et al. 2017; Nair et al. 2018).

Labels come from training scenes only: `LabelSet.add` refuses a state recorded on a held-out
scene, by label or by content (`suites.refuse_held_out`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch as th
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from vgpa_cli.errors import VgpaError
from vgpa_cli.machine import updating
from vgpa_cli.suites import refuse_held_out

KEYS = ("observation", "achieved_goal", "desired_goal")


@dataclass
class LabelSet:
    """Expert-labelled states of one option, scaled as the networks see them; with the next
    state and the env's reward when recorded along a trajectory (for the critic)."""

    obs: dict[str, list[np.ndarray]] = field(default_factory=lambda: {k: [] for k in KEYS})
    actions: list[np.ndarray] = field(default_factory=list)
    """The expert's action at the state (the label)."""
    next_obs: dict[str, list[np.ndarray]] = field(default_factory=lambda: {k: [] for k in KEYS})
    taken: list[np.ndarray] = field(default_factory=list)
    """The action actually taken there (the expert's or the learner's)."""
    rewards: list[float] = field(default_factory=list)
    dones: list[float] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.actions)

    def add(self, scenario, obs: dict[str, np.ndarray], label: np.ndarray,
            taken: np.ndarray, next_obs: dict[str, np.ndarray], reward: float,
            done: bool) -> None:
        refuse_held_out([scenario], "an expert's labels")
        for k in KEYS:
            self.obs[k].append(np.asarray(obs[k], dtype=np.float32).reshape(-1))
            self.next_obs[k].append(np.asarray(next_obs[k], dtype=np.float32).reshape(-1))
        self.actions.append(np.asarray(label, dtype=np.float32).reshape(-1))
        self.taken.append(np.asarray(taken, dtype=np.float32).reshape(-1))
        self.rewards.append(float(reward))
        self.dones.append(float(done))

    def extend(self, other: LabelSet) -> None:
        """`other`'s labels after this set's (a worker's trial, in the trials' order)."""
        for k in KEYS:
            self.obs[k] += other.obs[k]
            self.next_obs[k] += other.next_obs[k]
        self.actions += other.actions
        self.taken += other.taken
        self.rewards += other.rewards
        self.dones += other.dones

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray]) -> LabelSet:
        """The set `arrays()` wrote."""
        out = cls()
        for k in KEYS:
            out.obs[k] = list(data[f"obs.{k}"])
            out.next_obs[k] = list(data[f"next_obs.{k}"])
        out.actions, out.taken = list(data["actions"]), list(data["taken"])
        out.rewards = [float(r) for r in data["rewards"]]
        out.dones = [float(d) for d in data["dones"]]
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        out = {f"obs.{k}": np.stack(v) for k, v in self.obs.items()}
        out |= {f"next_obs.{k}": np.stack(v) for k, v in self.next_obs.items()}
        out |= {"actions": np.stack(self.actions), "taken": np.stack(self.taken),
                "rewards": np.asarray(self.rewards, np.float32),
                "dones": np.asarray(self.dones, np.float32)}
        return out


def _tensors(arrays: dict[str, np.ndarray], prefix: str, idx) -> dict[str, th.Tensor]:
    return {k: th.as_tensor(arrays[f"{prefix}.{k}"][idx]) for k in KEYS}


@updating
def bc_fit(model, labels: LabelSet, epochs: int, batch_size: int = 256, lr: float = 1e-3,
           rng: np.random.Generator | None = None, cosine: bool = False) -> float:
    """Behaviour cloning of `model.actor` (an SB3 TD3/DDPG actor) on `labels`; the actor's
    target is copied after. `cosine` anneals the learning rate to 0 over the epochs (a long
    final fit: measured offline on 73 k push labels, 3 × 256 units, 100 epochs, the share of
    held-out states whose action is off by > 0.3 fell from 27 % after 8 epochs to 7.5 %).
    Returns the last epoch's mean loss."""
    rng = rng or np.random.default_rng(0)
    data = labels.arrays()
    n = len(labels)
    if n == 0:
        raise VgpaError("behaviour cloning needs labelled states")
    actor = model.actor
    opt = th.optim.Adam(actor.parameters(), lr=lr)
    sched = th.optim.lr_scheduler.CosineAnnealingLR(opt, epochs) if cosine else None
    actor.set_training_mode(True)
    loss_sum = 0.0
    for _ in range(epochs):
        order = rng.permutation(n)
        loss_sum, batches = 0.0, 0
        for i in range(0, n, batch_size):
            idx = order[i:i + batch_size]
            pred = actor(_tensors(data, "obs", idx))
            loss = F.mse_loss(pred, th.as_tensor(data["actions"][idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += float(loss.detach())
            batches += 1
        loss_sum /= max(batches, 1)
        if sched is not None:
            sched.step()
    actor.set_training_mode(False)
    polyak_update(actor.parameters(), model.actor_target.parameters(), 1.0)
    return loss_sum


@updating
def pretrain_critic(model, labels: LabelSet, steps: int, batch_size: int = 256) -> float:
    """Policy evaluation of the (cloned) actor on the recorded transitions: the critic's clipped
    TD target r + γ·(1 − done)·min Q′(s′, π′(s′)) in [−1/(1 − γ), 0], soft target updates; the
    actor is left as it is. Returns the last loss."""
    data = labels.arrays()
    n = len(labels)
    rng = np.random.default_rng(1)
    floor = -1.0 / (1.0 - model.gamma)
    loss = th.zeros(())
    model.critic.set_training_mode(True)
    for _ in range(steps):
        idx = rng.integers(0, n, size=min(batch_size, n))
        obs, nxt = _tensors(data, "obs", idx), _tensors(data, "next_obs", idx)
        act = th.as_tensor(data["taken"][idx])
        r = th.as_tensor(data["rewards"][idx])[:, None]
        done = th.as_tensor(data["dones"][idx])[:, None]
        with th.no_grad():
            nq = th.cat(model.critic_target(nxt, model.actor_target(nxt)), dim=1)
            target = (r + (1 - done) * model.gamma * th.min(nq, dim=1, keepdim=True)[0]
                      ).clamp(floor, 0.0)
        loss = sum(F.mse_loss(q, target) for q in model.critic(obs, act))
        model.critic.optimizer.zero_grad()
        loss.backward()
        model.critic.optimizer.step()
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
    model.critic.set_training_mode(False)
    return float(loss.detach())


def actor_fn(model) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """The deterministic actor of `model` on one scaled observation (leading axis 1)."""
    def act(obs: dict[str, np.ndarray]) -> np.ndarray:
        with th.no_grad():
            x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
            return model.actor(x).numpy().reshape(-1)
    return act


def beta_schedule(iteration: int, beta0: float = 0.5) -> float:
    """DAgger's mixing: the expert acts with probability β0^i in iteration i (1 in the
    first: pure demonstrations)."""
    return float(beta0 ** iteration)
