"""The learners' networks and optimiser as the compiled updates compute them (`rl.fast`).

A torch network is read once into a static `Spec` (its layers: Linear, ReLU, Tanh,
LayerNorm) and its tensors; the update computes the same function on JAX arrays. Members of
an ensemble (the critics) have one spec and are stacked on a leading axis, so the ensemble
is one batched product (`stack_forward`), not one call per critic. The arithmetic is torch's:

- `Linear`: x·Wᵀ + b with W in torch's (out, in) layout;
- `LayerNorm`: (x − mean) / √(var + ε) · w + b, the biased variance;
- SB3's squashed Gaussian (`squashed_sample`): a = tanh(μ + σ·ε), log π = Σ log N(u; μ, σ)
  − Σ log(1 − a² + 10⁻⁶), log σ clipped to [−20, 2];
- `adam`: torch's Adam (β₁, β₂, ε; bias corrections; no weight decay, no AMSGrad) step for
  step, its moments in torch's `exp_avg` / `exp_avg_sq` and its `step`, so a checkpoint
  written after compiled updates resumes in either;
- `polyak`: SB3's `polyak_update`, target ← (1 − τ)·target + τ·online.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch as th
from torch import nn

from vgpa_cli.rl.jaxrt import jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""SB3's clip of the Gaussian actor's log σ."""
SQUASH_EPS = 1e-6
"""SB3's ε in the tanh correction of the log-likelihood."""


@dataclass(frozen=True)
class Spec:
    """A feed-forward network's layers, in order: ("linear",), ("relu",), ("tanh",),
    ("ln", ε). Hashable: it is part of a compiled update's static configuration."""

    layers: tuple[tuple[Any, ...], ...]

    @property
    def n_params(self) -> int:
        return 2 * sum(1 for layer in self.layers if layer[0] in ("linear", "ln"))


def read(seq: nn.Module) -> tuple[Spec, list[th.Tensor]]:
    """A torch `nn.Sequential` (SB3's `create_mlp`, with LayerNorms or not) as a spec and its
    tensors in the order the spec consumes them."""
    layers: list[tuple[Any, ...]] = []
    tensors: list[th.Tensor] = []
    for m in seq:
        if isinstance(m, nn.Linear):
            layers.append(("linear",))
            tensors += [m.weight, m.bias]
        elif isinstance(m, nn.LayerNorm):
            if m.weight is None or m.bias is None:
                raise ValueError("a LayerNorm without its affine parameters")
            layers.append(("ln", float(m.eps)))
            tensors += [m.weight, m.bias]
        elif isinstance(m, nn.ReLU):
            layers.append(("relu",))
        elif isinstance(m, nn.Tanh):
            layers.append(("tanh",))
        elif isinstance(m, nn.Flatten | nn.Identity):
            continue
        else:
            raise TypeError(f"no compiled form of {type(m).__name__}")
    return Spec(tuple(layers)), tensors


def forward(spec: Spec, params, x):
    """The network on a batch x (B, in)."""
    i = 0
    for layer in spec.layers:
        kind = layer[0]
        if kind == "linear":
            x = x @ params[i].T + params[i + 1]
            i += 2
        elif kind == "ln":
            mean = x.mean(axis=-1, keepdims=True)
            var = ((x - mean) ** 2).mean(axis=-1, keepdims=True)
            x = (x - mean) / jnp.sqrt(var + layer[1]) * params[i] + params[i + 1]
            i += 2
        elif kind == "relu":
            x = jnp.maximum(x, 0.0)
        elif kind == "tanh":
            x = jnp.tanh(x)
    return x


def stack_forward(spec: Spec, stacked, x):
    """Every member of a stacked ensemble (params with a leading member axis E) on the same
    batch x (B, in) or on one batch each (E, B, in): (E, B, out). One product chain per
    member, stacked after: on this CPU XLA runs separate dots faster than one batched
    contraction (measured: 5 critics of 64 × 64, forward and backward, 0.59 ms against
    0.86 ms by einsum and 0.69 ms by vmap; 2 of 256 × 256, 1.24 against 1.39 and 1.50)."""
    outs = [forward(spec, member(stacked, e), x if x.ndim == 2 else x[e])
            for e in range(stacked[0].shape[0])]
    return jnp.stack(outs)


def member(stacked, e: int = 0):
    """One member's parameters of a stacked network."""
    return [p[e] for p in stacked]


def gaussian_head(latent_spec: Spec, params, x):
    """SB3's SAC/TQC actor before sampling: (μ, log σ) from the latent MLP and the two
    linear heads (`params`: latent's, then μ's weight and bias, then log σ's)."""
    n = latent_spec.n_params
    h = forward(latent_spec, params[:n], x)
    mu = h @ params[n].T + params[n + 1]
    log_std = jnp.clip(h @ params[n + 2].T + params[n + 3], LOG_STD_MIN, LOG_STD_MAX)
    return mu, log_std


def squashed_sample(mu, log_std, eps):
    """SB3's `SquashedDiagGaussianDistribution`: the action tanh(μ + σ·ε) and its
    log-likelihood (B,), with the tanh correction."""
    std = jnp.exp(log_std)
    u = mu + std * eps
    a = jnp.tanh(u)
    log_prob = (-0.5 * eps ** 2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi)).sum(axis=-1)
    log_prob = log_prob - jnp.log(1.0 - a ** 2 + SQUASH_EPS).sum(axis=-1)
    return a, log_prob


@dataclass(frozen=True)
class AdamConf:
    """An optimiser's constants (read from the torch optimiser it stands for)."""

    b1: float = 0.9
    b2: float = 0.999
    eps: float = 1e-8


def tree_map(fn, *trees):
    from vgpa_cli.rl.jaxrt import jax

    return jax().tree_util.tree_map(fn, *trees)


def adam(conf: AdamConf, params, grads, m, v, step, lr):
    """One step of torch's Adam on a pytree: (params, m, v, step) after it."""
    step = step + 1.0
    bc1 = 1.0 - conf.b1 ** step
    bc2_sqrt = jnp.sqrt(1.0 - conf.b2 ** step)
    m = tree_map(lambda m_, g: m_ + (g - m_) * (1.0 - conf.b1), m, grads)
    v = tree_map(lambda v_, g: v_ * conf.b2 + (1.0 - conf.b2) * g * g, v, grads)
    size = lr / bc1
    params = tree_map(lambda p, m_, v_: p - size * m_ / (jnp.sqrt(v_) / bc2_sqrt + conf.eps),
                      params, m, v)
    return params, m, v, step


def polyak(target, online, tau: float):
    """SB3's soft target update."""
    return tree_map(lambda t, p: t * (1.0 - tau) + p * tau, target, online)


def mse(x, y):
    """torch's `F.mse_loss` (mean over every element)."""
    return ((x - y) ** 2).mean()


def huber(x, y, delta: float = 1.0):
    """torch's `F.smooth_l1_loss` with β = 1 (mean)."""
    d = jnp.abs(x - y)
    return jnp.where(d < delta, 0.5 * d * d / delta, d - 0.5 * delta).mean()
