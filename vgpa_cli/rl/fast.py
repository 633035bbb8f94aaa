"""Compiled updates: a learner's gradient steps as one XLA call, its torch modules kept equal.

Why. One TD3-style update of 64 × 64 networks costs 2.6 ms in eager torch here and 0.59 ms
jitted: the products are the same, the difference is autograd, the optimiser's loop, the
Polyak loop and a Python call per layer (docs/decisions/performance.md). So every learner
(`rl.ddpg`, `rl.td3`, `rl.sac`, `rl.tqc`, `rl.ibrl`, DIOL, behaviour cloning) writes its
gradient step once as a pure function of arrays, and `CompiledUpdate` runs n of them in
one compiled loop (`lax.fori_loop`) over batches sampled for all n at once.

The torch modules stay what everything else reads: acting, saving and loading (SB3's zip,
the checkpoints, resume), the shipped policy and its ONNX export never see JAX.
`TorchState` is the bridge:

- **read** the parameters (stacked per ensemble) and the torch optimisers' Adam moments
  and step into arrays, only when torch changed a tensor since the last write (its
  `_version`: a `load_state_dict`, a behaviour-cloning start, a checkpoint load);
- **write** the arrays back after every call (their version counters bumped, so any other
  compiled update bound to the same tensors reads them again), so the torch modules act
  with exactly the updated weights and a checkpoint saves the compiled optimiser's moments
  as torch's own.

Between calls the whole state is one flat vector (`Layout`), so a call moves one array in
and one out, not a hundred.

The number of steps n varies per call (an episode's length × the update ratio); the loop
is compiled per power-of-two `bucket` of n (its batches padded, its padding never run), so
a run compiles a handful of loops, cached on disk across processes (`rl.jaxrt`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th

from vgpa_cli.rl import nets as N
from vgpa_cli.rl.jaxrt import jax, jnp, lax

Arrays = dict[str, Any]


def bucket(n: int) -> int:
    """The compiled loop length for n steps: the next power of two (at least 1)."""
    return 1 << max(0, int(n) - 1).bit_length()


# ---------------------------------------------------------------------------- torch ↔ arrays
@dataclass
class Net:
    """One network (or an ensemble of identical ones) of a learner: its spec and its tensors,
    `members[e][k]` the k-th tensor of member e."""

    spec: N.Spec | None
    members: list[list[th.Tensor]]

    @classmethod
    def of(cls, *seqs: th.nn.Module) -> Net:
        """The stacked ensemble of `seqs` (one module: a single network, stacked as one)."""
        specs, members = zip(*(N.read(s) for s in seqs))
        if len(set(specs)) != 1:
            raise ValueError("an ensemble's members must have one architecture")
        return cls(specs[0], [list(m) for m in members])

    @classmethod
    def raw(cls, *tensors: th.Tensor) -> Net:
        """Plain tensors (SAC's log α, a Gaussian actor's heads) with no spec of their own."""
        return cls(None, [list(tensors)])


@dataclass
class Optimiser:
    """A torch Adam that the compiled update stands in for, over the named nets' tensors."""

    torch: th.optim.Optimizer
    nets: tuple[str, ...]


@dataclass(frozen=True)
class Layout:
    """Where each array of a learner's state lies in its one flat float32 vector: entries
    (path, offset, shape), the path ("params", net, k) for a net's k-th tensor (its members
    stacked), ("opt", optimiser, "m" | "v", net, k) for its Adam moments, ("opt",
    optimiser, "step"). One vector in and out of the compiled call instead of a hundred
    arrays: its dispatch and the write-back into torch are one copy each, not one an array."""

    entries: tuple[tuple[tuple, int, tuple[int, ...]], ...]
    size: int

    def unflatten(self, flat) -> dict[str, Any]:
        tree: dict[str, Any] = {"params": {}, "opt": {}}
        for path, offset, shape in self.entries:
            n = int(np.prod(shape)) if shape else 1
            node = tree
            for key in path[:-1]:
                node = node.setdefault(key, {})
            node[path[-1]] = flat[offset:offset + n].reshape(shape)
        return _lists(tree)

    def flatten(self, tree: dict[str, Any]):
        parts = []
        for path, _, _ in self.entries:
            node = tree
            for key in path:
                node = node[key]
            parts.append(jnp.ravel(node))
        return jnp.concatenate(parts)


def _lists(node):
    """Dicts keyed 0..k−1 (a net's tensors) as the lists the steps index."""
    if isinstance(node, dict):
        if node and all(isinstance(k, int) for k in node):
            return [_lists(node[k]) for k in range(len(node))]
        return {k: _lists(v) for k, v in node.items()}
    return node


@dataclass
class TorchState:
    """A learner's nets and optimisers as one flat vector (`Layout`): read from torch when
    torch changed a tensor since the last write, written back after every call."""

    nets: dict[str, Net]
    optimisers: dict[str, Optimiser] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for oname in self.optimisers:
            self._check_covers(oname)
        entries: list = []
        slots: list = []  # (tensor, its Adam moment's key or None, start, end) in the vector
        offset = 0

        def add(path, tensors, moment=None):
            nonlocal offset
            shape = (len(tensors), *tensors[0].shape) if tensors else ()
            entries.append((path, offset, tuple(shape)))
            per = int(np.prod(tensors[0].shape)) if tensors else 1
            for e, t in enumerate(tensors):  # member e: one contiguous slice
                slots.append((t, moment, offset + e * per, offset + (e + 1) * per))
            offset += per * max(1, len(tensors))

        for name, net in self.nets.items():
            for k in range(len(net.members[0])):
                add(("params", name, k), [m[k] for m in net.members])
        for oname, o in self.optimisers.items():
            for moment, key in (("m", "exp_avg"), ("v", "exp_avg_sq")):
                for name in o.nets:
                    net = self.nets[name]
                    for k in range(len(net.members[0])):
                        add(("opt", oname, moment, name, k), [m[k] for m in net.members],
                            (oname, key))
            add(("opt", oname, "step"), [])
        self.layout = Layout(tuple(entries), offset)
        self._slots = slots
        self._steps = [(path[1], off) for path, off, _ in entries if path[-1] == "step"]
        self._versions: list[int] | None = None
        self._flat: Any = None

    def _tensors(self) -> list[th.Tensor]:
        return [t for net in self.nets.values() for m in net.members for t in m]

    def _adam_state(self, name: str, t: th.Tensor) -> dict[str, th.Tensor]:
        opt = self.optimisers[name].torch
        state = opt.state[t]
        if "exp_avg" not in state:  # torch makes them at its first step; so do we
            state["step"] = th.tensor(0.0)
            state["exp_avg"] = th.zeros_like(t, memory_format=th.preserve_format)
            state["exp_avg_sq"] = th.zeros_like(t, memory_format=th.preserve_format)
        return state

    def _source(self, t: th.Tensor, moment) -> th.Tensor:
        return t if moment is None else self._adam_state(moment[0], t)[moment[1]]

    def _opt_tensors(self, oname: str) -> list[th.Tensor]:
        return [t for name in self.optimisers[oname].nets for m in self.nets[name].members
                for t in m]

    def conf(self, name: str) -> N.AdamConf:
        group = self.optimisers[name].torch.param_groups[0]
        if group.get("weight_decay", 0.0) or group.get("amsgrad", False):
            raise ValueError("the compiled Adam has no weight decay and no AMSGrad")
        b1, b2 = group["betas"]
        return N.AdamConf(float(b1), float(b2), float(group["eps"]))

    def dirty(self) -> bool:
        return self._versions is None or [t._version for t in self._tensors()] != self._versions

    def read(self):
        """The flat vector (cached while torch has not touched a tensor since the last
        write)."""
        if self._flat is not None and not self.dirty():
            return self._flat
        host = np.empty(self.layout.size, np.float32)
        for t, moment, a, b in self._slots:
            host[a:b] = self._source(t, moment).detach().cpu().numpy().reshape(-1)
        for oname, offset in self._steps:
            host[offset] = float(self._adam_state(oname, self._opt_tensors(oname)[0])["step"])
        self._flat = jnp.asarray(host)
        self._versions = [t._version for t in self._tensors()]
        return self._flat

    def _check_covers(self, oname: str) -> None:
        o = self.optimisers[oname]
        mine = {id(t) for name in o.nets for m in self.nets[name].members for t in m}
        theirs = {id(p) for g in o.torch.param_groups for p in g["params"]}
        if mine != theirs:
            raise ValueError(f"optimiser '{oname}' does not cover exactly the nets {o.nets}")

    def _targets(self) -> tuple[list, list]:
        """Where a write goes: (flat numpy view of each slot's tensor, start, end, the tensor
        if it is a parameter), and (each optimiser step tensor, its offset) — kept while the
        tensors are the same objects (an optimiser's `load_state_dict` makes new ones)."""
        ids = [id(self._source(t, m)) for t, m, _, _ in self._slots]
        if getattr(self, "_target_ids", None) != ids:
            self._views = [(self._source(t, m).detach().numpy().reshape(-1), a, b,
                            t if m is None else None) for t, m, a, b in self._slots]
            self._step_tensors = [(self._adam_state(oname, t)["step"], offset)
                                  for oname, offset in self._steps
                                  for t in self._opt_tensors(oname)]
            self._target_ids = ids
        return self._views, self._step_tensors

    def write(self, flat) -> None:
        """The vector back into the torch tensors and optimiser state, in place. This
        state's cache stays valid; another bound to the same tensors sees them changed
        (their version counters are bumped)."""
        from torch.autograd.graph import increment_version

        host = np.asarray(jax().device_get(flat))
        views, steps = self._targets()
        for view, a, b, param in views:
            view[...] = host[a:b]
            if param is not None:
                increment_version(param)
        for t, offset in steps:
            t.fill_(float(host[offset]))
        self._flat = flat
        self._versions = [t._version for t in self._tensors()]


# ---------------------------------------------------------------------------- the loop
def _loop(step: Callable, conf: Any, layout: Layout, columns: Columns | None,
          state: dict[str, Any], batch: Arrays, n, hyper: Arrays):
    """`n` gradient steps of `step` (n ≤ the batch's leading length) on the state whose nets
    and optimisers are the flat vector `state["flat"]` (`layout`); a batch of packed rows
    (`batch["packed"]`, `columns`) is unpacked step by step. The per-step metrics (a flat
    dict of scalars) summed, those named `last_…` the last step's."""
    state = {**{k: v for k, v in state.items() if k != "flat"}, **layout.unflatten(state["flat"])}

    def minibatch(i):
        mb = jax().tree_util.tree_map(lambda x: lax.dynamic_index_in_dim(x, i, 0, False), batch)
        return unpack(columns, mb["packed"]) if columns is not None else mb

    def one(i, mb_state):
        st, acc = mb_state
        st, metrics = step(conf, st, minibatch(i), hyper, i)
        return st, {k: v if k.startswith("last_") else acc[k] + v for k, v in metrics.items()}

    first = minibatch(0)
    shapes = jax().eval_shape(lambda s, b: step(conf, s, b, hyper, 0)[1], state, first)
    zeros = N.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    state, metrics = lax.fori_loop(0, n, one, (state, zeros))
    rest = {k: v for k, v in state.items() if k not in ("params", "opt")}
    return {**rest, "flat": layout.flatten(state)}, metrics


_COMPILED: Any = None


def compiled_loop():
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = jax().jit(_loop, static_argnums=(0, 1, 2, 3))
    return _COMPILED


Columns = tuple[tuple[tuple, int, int], ...]
"""Where each field of a packed transition row lies: (path, start, stop), path ("obs",
key), ("next_obs", key), ("actions",), ("rewards",), ("dones",), ("timeouts",)
(`rl.her.HerBuffer.columns`)."""


def unpack(columns: Columns, rows) -> dict[str, Any]:
    """Packed rows (…, width) as the batch dict the steps read (numpy or JAX arrays alike):
    `obs` and `next_obs` dicts, `actions`, `rewards` and `dones` ((…, 1); the sampler has
    folded the timeout into the done already)."""
    out: dict[str, Any] = {}
    for path, a, b in columns:
        if len(path) == 2:
            out.setdefault(path[0], {})[path[1]] = rows[..., a:b]
        elif path[0] != "timeouts":
            out[path[0]] = rows[..., a:b]
    return out


def pack(batch: dict[str, Any], columns: Columns) -> np.ndarray:
    """A batch dict (arrays with the same leading axes) as packed rows (`unpack`'s inverse)."""
    first = batch["actions"]
    rows = np.zeros((*first.shape[:-1], columns[-1][2]), np.float32)
    for path, a, b in columns:
        if len(path) == 2:
            rows[..., a:b] = batch[path[0]][path[1]]
        elif path[0] != "timeouts":
            rows[..., a:b] = batch[path[0]]
    return rows


def pad(batch: Arrays, n: int) -> Arrays:
    """Arrays of n steps (leading axis) padded with zeros to `bucket(n)` steps."""
    size = bucket(n)
    if size == n:
        return batch

    def grow(x):
        out = np.zeros((size, *x.shape[1:]), dtype=x.dtype)
        out[:n] = x
        return out
    return {k: (pad(v, n) if isinstance(v, dict) else grow(v)) for k, v in batch.items()}


OVERLAP, FIRST = 8, 4
"""From OVERLAP steps on, a call's batches are drawn in two parts, the larger second one
while XLA computes the first (JAX dispatches asynchronously): the sampling, a sixth of a
small learner's time, is mostly hidden behind the update, on the other core; the first
part is FIRST steps."""


class CompiledUpdate:
    """n gradient steps of a pure `step(conf, state, minibatch, hyper, i) -> (state,
    metrics)` on a learner's torch state, as one compiled call (or two, `OVERLAP`).

    `state` is `{"params": …, "opt": …, "key": …, **extra}` inside the step: the torch
    state's arrays (one vector between calls, `Layout`), a PRNG key (`seed`; kept here, and
    in a checkpoint by the learner that owns it) and what the algorithm adds (`extra`:
    arrays that are neither a net nor an optimiser). `hyper["n0"]`, when given, counts the
    updates before the call (a chunk's own start is added)."""

    def __init__(self, torch_state: TorchState, step: Callable, conf: Any, seed: int,
                 extra: Arrays | None = None) -> None:
        self.torch_state = torch_state
        self.step = step
        self.conf = conf
        self.key = jax().random.PRNGKey(int(seed) % (2**31))
        self.extra = dict(extra or {})

    def __call__(self, batch: Arrays | Callable[[int], Arrays], n: int,
                 hyper: Arrays | None = None, columns: Columns | None = None) -> dict[str, float]:
        """n steps on `batch` (arrays with a leading axis of n; or `{"packed": rows}` laid
        out by `columns`), or on what `batch(k)` draws for k steps — then in two halves
        from `OVERLAP` steps on, the second drawn while the first computes."""
        if n <= 0:
            return {}
        hyper = dict(hyper or {})
        state = {"flat": self.torch_state.read(), "key": self.key, **self.extra}
        # a short first chunk of a fixed length (one compiled shape): its batch is drawn
        # serially, the rest while it computes
        first = FIRST
        chunks = [n] if not callable(batch) or n < OVERLAP else [first, n - first]
        done, results = 0, []
        for k in chunks:
            rows = batch(k) if callable(batch) else batch
            h = {**hyper, **({"n0": hyper["n0"] + done} if "n0" in hyper else {})}
            # Python scalars: jit's C++ fast path takes them (numpy scalars cost ~0.2 ms more)
            h = {key: float(v) for key, v in h.items()}
            state, metrics = compiled_loop()(self.step, self.conf, self.torch_state.layout,
                                             columns, state, pad(rows, k), int(k), h)
            results.append(metrics)
            done += k
        self.key = state["key"]
        self.extra = {k: state[k] for k in self.extra}
        self.torch_state.write(state["flat"])
        out: dict[str, float] = {}
        for metrics in jax().device_get(results):
            for k, v in metrics.items():
                out[k] = float(v) if k.startswith("last_") else out.get(k, 0.0) + float(v)
        return out

    def key_state(self) -> np.ndarray:
        """The PRNG key's raw words (for a checkpoint)."""
        return np.asarray(jax().device_get(self.key))

    def set_key_state(self, words: np.ndarray) -> None:
        self.key = jnp.asarray(np.asarray(words, dtype=np.uint32))


def features(obs: dict[str, Any], keys: tuple[str, ...]):
    """The concatenated keys of a dict observation batch, as an SB3 extractor builds them."""
    return jnp.concatenate([obs[k] for k in keys], axis=-1)


def split(key, n: int):
    return jax().random.split(key, n)
