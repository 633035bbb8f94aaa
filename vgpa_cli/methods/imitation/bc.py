"""Demonstrations that start a learner (docs/design.md §5): behaviour cloning, DAgger, critic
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

Both fits are compiled (`rl.fast`): an epoch of behaviour cloning is one call over all its
mini-batches (the last, shorter one padded and weighted out), the critic's policy
evaluation is `rl.dpg`'s critic-only step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch as th
from stable_baselines3.common.utils import polyak_update

from vgpa_cli.errors import VgpaError
from vgpa_cli.rl import nets as N
from vgpa_cli.rl.dpg import extractor_keys
from vgpa_cli.rl.fast import CompiledUpdate, Net, Optimiser, TorchState
from vgpa_cli.rl.jaxrt import jax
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
        """The labels as arrays (kept until a label is added: a fit reads them every epoch)."""
        cached = self.__dict__.get("_arrays")
        if cached is not None and cached[0] == len(self):
            return cached[1]
        out = self._stack()
        self.__dict__["_arrays"] = (len(self), out)
        return out

    def _stack(self) -> dict[str, np.ndarray]:
        out = {f"obs.{k}": np.stack(v) for k, v in self.obs.items()}
        out |= {f"next_obs.{k}": np.stack(v) for k, v in self.next_obs.items()}
        out |= {"actions": np.stack(self.actions), "taken": np.stack(self.taken),
                "rewards": np.asarray(self.rewards, np.float32),
                "dones": np.asarray(self.dones, np.float32)}
        return out


@dataclass(frozen=True)
class BcConf:
    actor: N.Spec
    adam: N.AdamConf


def bc_step(conf: BcConf, st, mb, hyper, i):
    """One behaviour-cloning step: the weighted MSE of the actor's action against the
    expert's on a mini-batch (padding rows weigh 0), one Adam step."""
    w = mb["weight"]

    def loss_fn(ap):
        err = ((N.forward(conf.actor, N.member(ap), mb["x"]) - mb["action"]) ** 2).sum(axis=1)
        return (w * err).sum() / (w.sum() * mb["action"].shape[1])

    loss, g = jax().value_and_grad(loss_fn)(st["params"]["actor"])
    o = st["opt"]["actor"]
    actor, m, v, step = N.adam(conf.adam, st["params"]["actor"], g, o["m"]["actor"],
                               o["v"]["actor"], o["step"], hyper["lr"])
    return ({**st, "params": {"actor": actor},
             "opt": {"actor": {"m": {"actor": m}, "v": {"actor": v}, "step": step}}},
            {"loss": loss})


def _actor_features(model, arrays: dict[str, np.ndarray], prefix: str = "obs") -> np.ndarray:
    keys = extractor_keys(model.actor.features_extractor)
    return np.concatenate([arrays[f"{prefix}.{k}"] for k in keys], axis=1).astype(np.float32)


def bc_fit(model, labels: LabelSet, epochs: int, batch_size: int = 256, lr: float = 1e-3,
           rng: np.random.Generator | None = None, cosine: bool = False) -> float:
    """Behaviour cloning of `model.actor` (an SB3 TD3/DDPG actor) on `labels`, with a fresh
    Adam; the actor's target is copied after. `cosine` anneals the learning rate to 0 over
    the epochs (a long final fit: measured offline on 73 k push labels, 3 × 256 units, 100
    epochs, the share of held-out states whose action is off by > 0.3 fell from 27 % after 8
    epochs to 7.5 %). Returns the last epoch's mean loss (over its mini-batches)."""
    rng = rng or np.random.default_rng(0)
    data = labels.arrays()
    n = len(labels)
    if n == 0:
        raise VgpaError("behaviour cloning needs labelled states")
    actor = model.actor
    opt = th.optim.Adam(actor.parameters(), lr=lr)
    ts = TorchState({"actor": Net.of(actor.mu)}, {"actor": Optimiser(opt, ("actor",))})
    update = CompiledUpdate(ts, bc_step, BcConf(ts.nets["actor"].spec, ts.conf("actor")), 0)
    x, target = _actor_features(model, data), data["actions"].astype(np.float32)
    nb = -(-n // batch_size)
    loss = 0.0
    for e in range(epochs):
        order = np.zeros(nb * batch_size, np.int64)
        order[:n] = rng.permutation(n)
        weight = np.zeros(nb * batch_size, np.float32)
        weight[:n] = 1.0
        rate = lr * (1 + np.cos(np.pi * e / epochs)) / 2 if cosine else lr
        idx = order.reshape(nb, batch_size)
        got = update({"x": x[idx], "action": target[idx],
                      "weight": weight.reshape(nb, batch_size)}, nb, {"lr": rate})
        loss = got["loss"] / nb
    polyak_update(actor.parameters(), model.actor_target.parameters(), 1.0)
    return float(loss)


CRITIC_CHUNK = 128
"""Policy-evaluation steps per compiled call (their batches are drawn together)."""


def pretrain_critic(model, labels: LabelSet, steps: int, batch_size: int = 256) -> float:
    """Policy evaluation of the (cloned) actor on the recorded transitions: the critic's clipped
    TD target r + γ·(1 − done)·min Q′(s′, π′(s′)) in [−1/(1 − γ), 0], soft target updates; the
    actor is left as it is (`rl.dpg.CompiledDPG.fit_critic`). Returns the last loss."""
    data = labels.arrays()
    n = len(labels)
    rng = np.random.default_rng(1)
    rows = min(batch_size, n)
    loss = 0.0
    keys = ("achieved_goal", "desired_goal", "observation")
    for done_steps in range(0, steps, CRITIC_CHUNK):
        k = min(CRITIC_CHUNK, steps - done_steps)
        idx = rng.integers(0, n, size=(k, rows))
        batch = {"obs": {key: data[f"obs.{key}"][idx] for key in keys},
                 "next_obs": {key: data[f"next_obs.{key}"][idx] for key in keys},
                 "actions": data["taken"][idx], "rewards": data["rewards"][idx][..., None],
                 "dones": data["dones"][idx][..., None]}
        loss = model.fit_critic(batch, k)
    return float(loss)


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
