"""DIOL — double intra-option learning, the high level (docs/design.md §5; Yang et al. 2021).

Q(s, g^H, ·) has one output per option. A transition is stored at every primitive step, with
the option that ran and whether it ended at s′ (β). The intra-option target is

    U(s′, o) = (1 − β)·Q′(s′, o) + β·max_o′ Q′(s′, o′)       (continue the option, or re-choose)
    y = clamp(r + γ·(1 − done)·min(U₁, U₂), −1/(1 − γ), 0)

with two Q networks and their soft-updated targets (the min of the two target values: clipped
double Q), a Huber loss and ε-greedy acting. Rewards are Eq. 7's 0/−1, so every value lies in
[−1/(1 − γ), 0]: the clamp only removes what bootstrapping errors add.

A transition may also carry a multi-step return (`high.returns = "option"`): the
discounted rewards from its step to the end of its option, with s′ the state where the
option ended and the discount γ^k of the k steps between (`discount`; one step: γ). The
target is then `R + discount·(1 − done)·min(U₁, U₂)`: every step of an option still updates
Q(s, o) (intra-option), but a push of 40 steps bootstraps from where it ended rather than
through 40 one-step links — with γ = 0.99 a one-step chain of that length needs hundreds of
sweeps to carry the hand-over's value back to the push's first state (measured: after 100
epochs the push's values sat at the floor −1/(1 − γ) while pushes harvested 82 % of the
time, docs/decisions/agent.md).

Options may have initiation sets (`high.initiation_sets`): a transition then carries
which options are available at s′ (`next_avail`), and the re-choice at an option's end takes
the max over those only; acting chooses among the available ones (`avail`). Without it every
option is available everywhere, as before.

The update is compiled (`rl.fast`): `diol_step` is one gradient step of both nets (the
target, the Huber losses, DQfD's margin, one Adam step, the soft target update), and a call
to `DIOL.train` runs all its steps at once on batches drawn together. The torch nets stay
what acting and saving read.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from vgpa_cli.rl import nets as N
from vgpa_cli.rl.fast import CompiledUpdate, Net, Optimiser, TorchState
from vgpa_cli.rl.jaxrt import jax, jnp


class OptionReplay:
    """A ring buffer of intra-option transitions (s, g^H, o, r, s′, β, done, discount) as
    numpy arrays."""

    FIELDS = ("obs", "goal", "option", "reward", "next_obs", "ended", "done", "discount",
              "next_avail", "guided", "avail")

    def __init__(self, size: int, obs_dim: int, goal_dim: int, gamma: float = 0.95,
                 n_options: int = 2) -> None:
        self.gamma = float(gamma)
        self.size = int(size)
        widths = {"obs": obs_dim, "goal": goal_dim, "option": 1, "reward": 1, "next_obs": obs_dim,
                  "ended": 1, "done": 1, "discount": 1, "next_avail": n_options, "guided": 1,
                  "avail": n_options}
        columns, start = [], 0
        for name in self.FIELDS:
            columns.append(((name,), start, start + widths[name]))
            start += widths[name]
        self.columns = tuple(columns)
        """Where each field lies in a row (`rl.fast.unpack`): a transition is one row of
        `rows`, and a batch one gather of rows; every field below is a view of its columns."""
        self.rows = np.zeros((size, start), np.float32)
        self._views()
        self.discount[:] = self.gamma
        self.next_avail[:] = 1.0
        self.avail[:] = 1.0
        self.pos = 0
        self.full = False
        self.written = 0
        self.row_log = None

    def _views(self) -> None:
        for (name,), a, b in self.columns:
            view = self.rows[:, a:b]
            setattr(self, name, view if b - a > 1 or name in ("obs", "next_obs", "goal")
                    else view[:, 0])
    # (`obs`, `goal`, `next_obs` (size, d); `option`, `reward`, `ended`, `done`, `discount`,
    # `guided` (size,); `next_avail`, `avail` (size, options); `guided`: 1 where the row is a
    # decision of the vision-guided rule, the first step of an option it chose — the
    # large-margin loss's demonstrations; `avail`: the options open at s)

    def __getstate__(self) -> dict:
        """A copy keeps the rows; the field views are made again from them."""
        return {k: v for k, v in self.__dict__.items() if k not in self.FIELDS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._views()

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def add(self, obs, goal, option: int, reward: float, next_obs, ended: bool,
            done: bool, discount: float | None = None, next_avail=None,
            guided: bool = False, avail=None) -> None:
        i = self.pos
        self.guided[i] = float(guided)
        self.avail[i] = 1.0 if avail is None else avail
        self.obs[i], self.goal[i], self.option[i] = obs, goal, option
        self.reward[i], self.next_obs[i] = reward, next_obs
        self.ended[i], self.done[i] = float(ended), float(done)
        self.discount[i] = self.gamma if discount is None else float(discount)
        self.next_avail[i] = 1.0 if next_avail is None else next_avail
        self.pos = (i + 1) % self.size
        self.full = self.full or self.pos == 0
        self.written += 1

    def sample_steps(self, n: int, rows: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """n batches of `rows` transitions as packed rows, `{"packed": (n, rows, width)}`
        (`columns` says where each field lies)."""
        idx = rng.integers(0, len(self), size=n * rows)
        return {"packed": np.take(self.rows, idx, axis=0).reshape(n, rows, -1)}

    def save(self, path: Path) -> None:
        """The rows changed since the last save into the part's row files
        (`vgpa_cli.rowfile`), the count and the ring's state into `path`."""
        from vgpa_cli.rowfile import write_rows

        self.row_log = write_rows(Path(path).parent, {"rows": self.rows},
                                  getattr(self, "row_log", None), pos=self.pos,
                                  full=self.full, written=self.written)
        np.savez(path, log=np.array(self.row_log.to_json()))

    def load(self, path: Path) -> None:
        from vgpa_cli.rowfile import RowLog, read_rows

        with np.load(path) as d:
            if "log" not in d.files:  # a whole buffer, saved before issue 36's row files
                n = len(d["obs"])
                for f in self.FIELDS:
                    if f in d.files:  # saved before `discount`/`next_avail`/`guided`: one
                        getattr(self, f)[:n] = d[f]  # step, all open, no demonstrations
                self.pos, self.full = int(d["pos"]), bool(d["full"])
                self.written = n
                return
            log = RowLog.from_json(str(d["log"]))
        self.rows[:log.rows] = read_rows(Path(path).parent, log)["rows"]
        self.pos, self.full, self.written = log.pos, log.full, log.written
        self.row_log = log


def diol_target(reward, done, ended, option, q1_next, q2_next, gamma: float,
                discount=None, next_avail=None):
    """The intra-option, clipped double-Q target y for a batch (q*_next: target nets at s′,
    shape (batch, options)); `discount` per row (γ^k of a k-step return; None: γ, one step);
    `next_avail` the options available at s′ (None: all); see the module docstring."""
    option = jnp.asarray(option).astype(jnp.int32)

    def u(q):
        q = jnp.asarray(q)
        cont = jnp.take_along_axis(q, option[:, None], axis=1)[:, 0]
        choice = q if next_avail is None else jnp.where(jnp.asarray(next_avail) < 0.5, -1e9, q)
        return (1.0 - ended) * cont + ended * choice.max(axis=1)
    d = gamma if discount is None else discount
    y = reward + d * (1.0 - done) * jnp.minimum(u(q1_next), u(q2_next))
    return jnp.clip(y, -1.0 / (1.0 - gamma), 0.0)


def margin_loss(q, option, avail, margin: float):
    """DQfD's large-margin loss (Hester et al. 2018) on demonstrated choices, per row:
    `max_o [Q(s, o) + m·1(o ≠ o_E)] − Q(s, o_E)` over the options open at s (`avail`), 0
    once the demonstrated option `o_E` leads every other by the margin `m`."""
    option = jnp.asarray(option).astype(jnp.int32)
    onehot = option[:, None] == jnp.arange(q.shape[1])[None, :]
    lead = jnp.where(jnp.asarray(avail) < 0.5, -1e9, q + margin * (1.0 - onehot))
    return lead.max(axis=1) - jnp.take_along_axis(q, option[:, None], axis=1)[:, 0]


@dataclass(frozen=True)
class DiolConf:
    net: N.Spec
    gamma: float
    tau: float
    margin: float
    adam: N.AdamConf


def diol_step(conf: DiolConf, st, mb, hyper, i):
    """One update of both option-value nets (module doc)."""
    P, O = st["params"], st["opt"]
    mb = {k: v[..., 0] if v.shape[-1] == 1 and k not in ("obs", "next_obs", "goal") else v
          for k, v in mb.items()}  # one-column fields as vectors
    x = jnp.concatenate([mb["obs"], mb["goal"]], axis=1)
    x_next = jnp.concatenate([mb["next_obs"], mb["goal"]], axis=1)
    q_next = N.stack_forward(conf.net, P["q_t"], x_next)  # (2, B, options)
    y = diol_target(mb["reward"], mb["done"], mb["ended"], mb["option"], q_next[0], q_next[1],
                    conf.gamma, mb["discount"], mb["next_avail"])
    option = mb["option"].astype(jnp.int32)
    guided = mb["guided"] > 0
    n_guided = jnp.maximum(guided.sum(), 1)

    def loss_fn(qp):
        q_all = N.stack_forward(conf.net, qp, x)
        loss = 0.0
        for q in (q_all[0], q_all[1]):
            chosen = jnp.take_along_axis(q, option[:, None], axis=1)[:, 0]
            loss = loss + N.huber(chosen, y)
            if conf.margin > 0:
                ml = margin_loss(q, option, mb["avail"], conf.margin)
                loss = loss + jnp.where(guided, ml, 0.0).sum() / n_guided
        return loss

    loss, g = jax().value_and_grad(loss_fn)(P["q"])
    o = O["q"]
    q, m, v, step = N.adam(conf.adam, P["q"], g, o["m"]["q"], o["v"]["q"], o["step"], hyper["lr"])
    P = {"q": q, "q_t": N.polyak(P["q_t"], q, conf.tau)}
    return ({**st, "params": P, "opt": {"q": {"m": {"q": m}, "v": {"q": v}, "step": step}}},
            {"last_loss": loss})


class DIOL:
    """The high-level learner: two option-value networks over (state, g^H)."""

    def __init__(self, obs_dim: int, goal_dim: int = 2, n_options: int = 2,
                 hidden: tuple[int, ...] = (64, 64), lr: float = 1e-3, gamma: float = 0.95,
                 tau: float = 0.05, batch_size: int = 128, buffer_size: int = 100_000,
                 seed: int = 0, margin: float = 0.0) -> None:
        self.margin = float(margin)
        """DQfD's margin on the vision-guided rule's decisions (`margin_loss`); 0: none."""
        self.obs_dim, self.goal_dim, self.n_options = obs_dim, goal_dim, n_options
        self.gamma, self.tau, self.batch_size = gamma, tau, batch_size
        th.manual_seed(seed)
        self.q1 = self._net(hidden)
        self.q2 = self._net(hidden)
        self.q1_target = copy.deepcopy(self.q1)
        self.q2_target = copy.deepcopy(self.q2)
        params = list(self.q1.parameters()) + list(self.q2.parameters())
        self.optimizer = th.optim.Adam(params, lr=lr)
        self.buffer = OptionReplay(buffer_size, obs_dim, goal_dim, gamma, n_options)
        self.rng = np.random.default_rng(seed)
        self.n_updates = 0
        self._compiled: CompiledUpdate | None = None

    def _net(self, hidden: tuple[int, ...]) -> nn.Module:
        return nn.Sequential(*create_mlp(self.obs_dim + self.goal_dim, self.n_options,
                                         list(hidden)))

    # ------------------------------------------------------------------ acting
    @th.no_grad()
    def values(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Q(s, g^H, ·) as the mean of the two online nets, for one state."""
        x = th.as_tensor(np.concatenate([obs, goal])[None], dtype=th.float32)
        return ((self.q1(x) + self.q2(x)) / 2.0).numpy()[0]

    def greedy(self, obs: np.ndarray, goal: np.ndarray, avail=None) -> int:
        """argmax Q over the options available here (`avail`, None: all)."""
        q = self.values(obs, goal)
        if avail is not None:
            q = np.where(np.asarray(avail, bool), q, -np.inf)
        return int(np.argmax(q))

    def act(self, obs: np.ndarray, goal: np.ndarray, epsilon: float,
            rng: np.random.Generator, avail=None) -> int:
        """ε-greedy among the available options: a uniformly random one with probability ε."""
        if rng.random() < epsilon:
            if avail is None:
                return int(rng.integers(self.n_options))
            return int(rng.choice(np.flatnonzero(np.asarray(avail, bool))))
        return self.greedy(obs, goal, avail)

    # ------------------------------------------------------------------ learning
    def store(self, obs, goal, option: int, reward: float, next_obs, ended: bool,
              done: bool, discount: float | None = None, next_avail=None,
              guided: bool = False, avail=None) -> None:
        self.buffer.add(obs, goal, option, reward, next_obs, ended, done, discount, next_avail,
                        guided, avail)

    def compiled(self) -> CompiledUpdate:
        if self._compiled is None:
            ts = TorchState({"q": Net.of(self.q1, self.q2), "q_t": Net.of(self.q1_target,
                                                                        self.q2_target)},
                            {"q": Optimiser(self.optimizer, ("q",))})
            conf = DiolConf(ts.nets["q"].spec, float(self.gamma), float(self.tau),
                            float(self.margin), ts.conf("q"))
            self._compiled = CompiledUpdate(ts, diol_step, conf, 0)
        return self._compiled

    def train(self, gradient_steps: int) -> float | None:
        """`gradient_steps` Huber-loss updates of both nets, each followed by a soft target
        update, compiled; returns the last loss (None if the buffer holds less than one
        batch)."""
        if len(self.buffer) < self.batch_size or gradient_steps <= 0:
            return None
        batch = self.buffer.sample_steps(gradient_steps, self.batch_size, self.rng)
        update = self.compiled()
        metrics = update(batch, gradient_steps, {"lr": self.optimizer.param_groups[0]["lr"]},
                         self.buffer.columns)
        self.n_updates += gradient_steps
        return metrics["last_loss"]

    # ------------------------------------------------------------------ saving
    def save(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        th.save({"q1": self.q1.state_dict(), "q2": self.q2.state_dict(),
                 "q1_target": self.q1_target.state_dict(),
                 "q2_target": self.q2_target.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "n_updates": self.n_updates,
                 "rng": self.rng.bit_generator.state}, folder / "diol.pt")
        self.buffer.save(folder / "diol_buffer.npz")

    def save_policy(self, path: Path) -> None:
        """The two online option-value nets only (what `values` and `greedy` read): a
        shipped policy's `diol.pt`, without target nets, optimiser or sampling state."""
        th.save({"q1": self.q1.state_dict(), "q2": self.q2.state_dict()}, path)

    def load(self, folder: Path, with_buffer: bool = True) -> None:
        """`save`'s files, or `save_policy`'s nets alone (then the targets copy the nets and
        the optimiser starts fresh: enough to act, not to resume training)."""
        d = th.load(folder / "diol.pt", weights_only=False)
        for name in ("q1", "q2"):
            getattr(self, name).load_state_dict(d[name])
        if "optimizer" not in d:  # a policy-only file (`save_policy`)
            if with_buffer:
                raise ValueError(f"{folder / 'diol.pt'} holds DIOL's nets only: it cannot "
                                 "resume training")
            self.q1_target.load_state_dict(d["q1"])
            self.q2_target.load_state_dict(d["q2"])
            return
        for name in ("q1_target", "q2_target", "optimizer"):
            getattr(self, name).load_state_dict(d[name])
        self.n_updates = int(d["n_updates"])
        self.rng.bit_generator.state = d["rng"]
        if with_buffer:
            self.buffer.load(folder / "diol_buffer.npz")
