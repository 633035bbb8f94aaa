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
- **write** the arrays back after every call (`copy_`, which counts as a change for any
  other compiled update bound to the same tensors), so the torch modules act with exactly
  the updated weights and a checkpoint saves the compiled optimiser's moments as torch's
  own.

The number of steps n varies per call (an episode's length × the update ratio); the loop
is compiled per power-of-two `bucket` of n (its batches padded, its padding never run), so
a run compiles a handful of loops, cached on disk across processes (`rl.jaxrt`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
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


@dataclass
class TorchState:
    """The arrays of a learner's nets and optimisers, read from and written into torch."""

    nets: dict[str, Net]
    optimisers: dict[str, Optimiser] = field(default_factory=dict)
    _versions: list[int] | None = None
    _state: dict[str, Any] | None = None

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

    def conf(self, name: str) -> N.AdamConf:
        group = self.optimisers[name].torch.param_groups[0]
        if group.get("weight_decay", 0.0) or group.get("amsgrad", False):
            raise ValueError("the compiled Adam has no weight decay and no AMSGrad")
        b1, b2 = group["betas"]
        return N.AdamConf(float(b1), float(b2), float(group["eps"]))

    def lr(self, name: str) -> float:
        return float(self.optimisers[name].torch.param_groups[0]["lr"])

    def dirty(self) -> bool:
        return self._versions is None or [t._version for t in self._tensors()] != self._versions

    def read(self) -> dict[str, Any]:
        """The arrays (cached while torch has not touched a tensor since the last write)."""
        if self._state is not None and not self.dirty():
            return self._state
        as_np = lambda t: t.detach().cpu().numpy()  # noqa: E731
        params = {name: stack_of(net, as_np) for name, net in self.nets.items()}
        opt: dict[str, Any] = {}
        for oname, o in self.optimisers.items():
            self._check_covers(oname)
            m, v = {}, {}
            for name in o.nets:
                net = self.nets[name]
                m[name] = stack_of(net, lambda t: self._adam_state(oname, t)["exp_avg"].numpy())
                v[name] = stack_of(net, lambda t: self._adam_state(oname, t)["exp_avg_sq"].numpy())
            first = self.nets[o.nets[0]].members[0][0]
            step = float(self._adam_state(oname, first)["step"])
            opt[oname] = {"m": m, "v": v, "step": jnp.asarray(step, jnp.float32)}
        self._state = {"params": params, "opt": opt}
        self._versions = [t._version for t in self._tensors()]
        return self._state

    def _check_covers(self, oname: str) -> None:
        o = self.optimisers[oname]
        mine = {id(t) for name in o.nets for m in self.nets[name].members for t in m}
        theirs = {id(p) for g in o.torch.param_groups for p in g["params"]}
        if mine != theirs:
            raise ValueError(f"optimiser '{oname}' does not cover exactly the nets {o.nets}")

    def write(self, state: dict[str, Any]) -> None:
        """The arrays back into the torch tensors and optimiser state, in place; this
        state's cache stays valid, another's bound to the same tensors sees them changed."""
        params = jax().device_get(state["params"])
        with th.no_grad():
            for name, net in self.nets.items():
                put(net, params[name])
        for oname, o in self.optimisers.items():
            got = jax().device_get(state["opt"][oname])
            for name in o.nets:
                net = self.nets[name]
                for e, m in enumerate(net.members):
                    for k, t in enumerate(m):
                        st = self._adam_state(oname, t)
                        st["exp_avg"].numpy()[...] = got["m"][name][k][e]
                        st["exp_avg_sq"].numpy()[...] = got["v"][name][k][e]
                        st["step"].fill_(float(got["step"]))
        self._state = state
        self._versions = [t._version for t in self._tensors()]


def stack_of(net: Net, get: Callable[[th.Tensor], np.ndarray]) -> list[Any]:
    """The net's k-th tensors of every member, stacked on a leading member axis."""
    return [jnp.asarray(np.stack([get(m[k]) for m in net.members]))
            for k in range(len(net.members[0]))]


def put(net: Net, arrays: Sequence[np.ndarray]) -> None:
    with warnings.catch_warnings():  # read-only arrays, only read from here
        warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
        for e, m in enumerate(net.members):
            for k, t in enumerate(m):
                t.copy_(th.from_numpy(np.ascontiguousarray(arrays[k][e])))


# ---------------------------------------------------------------------------- the loop
def _loop(step: Callable, conf: Any, state: dict[str, Any], batch: Arrays, n, hyper: Arrays):
    """`n` gradient steps of `step` (n ≤ the batch's leading length); the per-step metrics
    (a flat dict of scalars) summed, those named `last_…` the last step's."""
    def one(i, mb_state):
        st, acc = mb_state
        mb = jax().tree_util.tree_map(lambda x: lax.dynamic_index_in_dim(x, i, 0, False), batch)
        st, metrics = step(conf, st, mb, hyper, i)
        return st, {k: v if k.startswith("last_") else acc[k] + v for k, v in metrics.items()}

    first = jax().tree_util.tree_map(lambda x: x[0], batch)
    shapes = jax().eval_shape(lambda s, b: step(conf, s, b, hyper, 0)[1], state, first)
    zeros = N.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    return lax.fori_loop(0, n, one, (state, zeros))


_COMPILED: Any = None


def compiled_loop():
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = jax().jit(_loop, static_argnums=(0, 1))
    return _COMPILED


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


class CompiledUpdate:
    """n gradient steps of a pure `step(conf, state, minibatch, hyper, i) -> (state,
    metrics)` on a learner's torch state, as one compiled call.

    `state` is `{"params": …, "opt": …, "key": …, **extra}`: the torch state's arrays, a
    PRNG key (`seed`; kept here, and in a checkpoint by the learner that owns it) and what
    the algorithm adds (`extra`: arrays that are neither a net nor an optimiser)."""

    def __init__(self, torch_state: TorchState, step: Callable, conf: Any, seed: int,
                 extra: Arrays | None = None) -> None:
        self.torch_state = torch_state
        self.step = step
        self.conf = conf
        self.key = jax().random.PRNGKey(int(seed) % (2**31))
        self.extra = dict(extra or {})

    def __call__(self, batch: Arrays, n: int, hyper: Arrays | None = None) -> dict[str, float]:
        if n <= 0:
            return {}
        state = dict(self.torch_state.read())
        state["key"] = self.key
        state.update(self.extra)
        hyper = {k: jnp.asarray(v, jnp.float32) for k, v in (hyper or {}).items()}
        new, metrics = compiled_loop()(self.step, self.conf, state, pad(batch, n),
                                       jnp.asarray(n, jnp.int32), hyper)
        self.key = new["key"]
        self.extra = {k: new[k] for k in self.extra}
        self.torch_state.write({"params": new["params"], "opt": new["opt"]})
        return {k: float(v) for k, v in jax().device_get(metrics).items()}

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
