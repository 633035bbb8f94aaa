"""Textbook jitted updates, written apart from the package: the reference `learner_speed.py`
holds each of the project's updates against.

What a reference is: the same networks (layer sizes, LayerNorms, ensemble size, quantiles),
the same batch, the same losses and optimiser (optax's Adam, Polyak by
`optax.incremental_update`), jitted and scanned 16 updates to a call over batches already on
the device — the update with nothing around it, i.e. what this CPU can do for it. The
project's update is timed the way it trains (its batches sampled from its HER buffer, the
torch modules written back), so the ratio is the overhead of the project's path over the
bare computation. Nothing here imports `vgpa_cli`'s compiled code.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

SCAN = 16


@dataclass(frozen=True)
class Shape:
    """An update's networks and batch."""

    kind: str            # dpg, td3, ibrl, sac, tqc, bc, diol
    obs: int             # actor input
    critic_obs: int      # critic input (without the action)
    act: int
    hidden: tuple[int, ...]
    batch: int
    critics: int = 1
    layer_norm: bool = False
    quantiles: int = 0
    drop: int = 0
    pair: int = 0


def init_mlp(key, sizes, layer_norm=False):
    params = []
    for k, (i, o) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
        layer = {"w": jax.random.normal(k, (i, o)) / np.sqrt(i), "b": jnp.zeros(o)}
        if layer_norm and o != sizes[-1]:
            layer |= {"g": jnp.ones(o), "beta": jnp.zeros(o)}
        params.append(layer)
    return params


def mlp(params, x, out=None):
    for i, layer in enumerate(params):
        x = x @ layer["w"] + layer["b"]
        if i < len(params) - 1:
            if "g" in layer:
                m, v = x.mean(-1, keepdims=True), x.var(-1, keepdims=True)
                x = (x - m) / jnp.sqrt(v + 1e-5) * layer["g"] + layer["beta"]
            x = jax.nn.relu(x)
    return jnp.tanh(x) if out == "tanh" else x


def ensemble(params, x):
    return jax.vmap(lambda p: mlp(p, x))(params)  # (E, B, out)


def make(shape: Shape, seed: int = 0):
    """(params, optimiser states, one batch of SCAN steps, the scanned update, one step)."""
    key = jax.random.PRNGKey(seed)
    ka, kc, kb = jax.random.split(key, 3)
    s = shape
    adam = optax.adam(1e-3)
    if s.kind in ("bc",):
        actor = init_mlp(ka, (s.obs, *s.hidden, s.act))
        params = {"actor": actor}
    elif s.kind == "diol":
        q = jax.vmap(lambda k: init_mlp(k, (s.obs, *s.hidden, s.act)))(jax.random.split(kc, 2))
        params = {"q": q, "q_t": q}
    else:
        head = 2 * s.act if s.kind in ("sac", "tqc") else s.act
        actor = init_mlp(ka, (s.obs, *s.hidden, head))
        out = s.quantiles or 1
        critic = jax.vmap(lambda k: init_mlp(k, (s.critic_obs + s.act, *s.hidden, out),
                                             s.layer_norm))(jax.random.split(kc, s.critics))
        params = {"actor": actor, "critic": critic, "actor_t": actor, "critic_t": critic}
        if s.kind == "ibrl":
            params["il"] = actor
        if s.kind in ("sac", "tqc"):
            params["log_alpha"] = jnp.zeros(())
    trainable = {k: v for k, v in params.items() if k in ("actor", "critic", "q", "log_alpha")}
    opt = {k: adam.init(v) for k, v in trainable.items()}
    r = np.random.default_rng(seed)
    n = s.batch
    batch = {"x": r.uniform(-1, 1, (SCAN, n, s.obs)), "xc": r.uniform(-1, 1, (SCAN, n, s.critic_obs)),
             "a": r.uniform(-1, 1, (SCAN, n, s.act)), "r": -r.integers(0, 2, (SCAN, n, 1)),
             "d": r.integers(0, 2, (SCAN, n, 1)), "o": r.integers(0, s.act, (SCAN, n))}
    batch = jax.device_put({k: jnp.asarray(v, jnp.int32 if k == "o" else jnp.float32)
                            for k, v in batch.items()})
    step = partial(_step, s, adam)

    def scanned(params, opt, batch, key):
        def body(carry, mb_i):
            p, o, k = carry
            k, sub = jax.random.split(k)
            p, o = step(p, o, mb_i[0], sub, mb_i[1])
            return (p, o, k), None
        (params, opt, key), _ = jax.lax.scan(body, (params, opt, key),
                                             (batch, jnp.arange(SCAN)))
        return params, opt, key
    return params, opt, batch, jax.jit(scanned), jax.jit(step)


def _apply(adam, params, opt, name, grads):
    upd, opt[name] = adam.update(grads, opt[name], params[name])
    params[name] = optax.apply_updates(params[name], upd)


def _step(s: Shape, adam, params, opt, mb, key, i=1):
    params, opt = dict(params), dict(opt)
    g, tau = 0.98, 0.05
    k1, k2, k3 = jax.random.split(key, 3)
    x, xc, a, r, d = mb["x"], mb["xc"], mb["a"], mb["r"], mb["d"]
    if s.kind == "bc":
        def loss(p):
            return ((mlp(p, x, "tanh") - a) ** 2).mean()
        _apply(adam, params, opt, "actor", jax.grad(loss)(params["actor"]))
        return params, opt
    if s.kind == "diol":
        o = mb["o"]
        qn = ensemble(params["q_t"], x)
        u = jnp.take_along_axis(qn, o[None, :, None], 2)[..., 0].min(0)
        y = jnp.clip(r[:, 0] + g * (1 - d[:, 0]) * u, -1 / (1 - g), 0)

        def loss(p):
            q = jnp.take_along_axis(ensemble(p, x), o[None, :, None], 2)[..., 0]
            return optax.huber_loss(q, y[None]).mean() * 2
        _apply(adam, params, opt, "q", jax.grad(loss)(params["q"]))
        params["q_t"] = optax.incremental_update(params["q"], params["q_t"], tau)
        return params, opt
    if s.kind in ("sac", "tqc"):
        def act(p, xx, k):
            out = mlp(p, xx)
            mu, ls = out[:, :s.act], jnp.clip(out[:, s.act:], -20, 2)
            e = jax.random.normal(k, mu.shape)
            u = mu + jnp.exp(ls) * e
            ac = jnp.tanh(u)
            lp = (-0.5 * e ** 2 - ls - 0.919).sum(1) - jnp.log(1 - ac ** 2 + 1e-6).sum(1)
            return ac, lp
        alpha = jnp.exp(params["log_alpha"])
        _, lp = act(params["actor"], x, k1)
        _apply(adam, params, opt, "log_alpha", -(lp + s.act).mean())
        an, lpn = act(params["actor"], x, k2)
        qn = ensemble(params["critic_t"], jnp.concatenate([xc, an], 1))
        if s.quantiles:
            pooled = jnp.sort(qn.transpose(1, 0, 2).reshape(s.batch, -1), 1)
            pooled = pooled[:, :pooled.shape[1] - s.drop * s.critics]
            y = r + (1 - d) * g * (pooled - alpha * lpn[:, None])
            tau_q = (jnp.arange(s.quantiles) + 0.5) / s.quantiles

            def closs(p):
                q = ensemble(p, jnp.concatenate([xc, a], 1)).transpose(1, 0, 2)
                delta = y[:, None, None, :] - q[..., None]
                hub = jnp.where(jnp.abs(delta) > 1, jnp.abs(delta) - 0.5, 0.5 * delta ** 2)
                return (jnp.abs(tau_q[None, None, :, None] - (delta < 0)) * hub).mean()
        else:
            vals = qn[..., 0]
            if s.pair:
                vals = vals[jax.random.permutation(k3, s.critics)[:s.pair]]
            y = r + (1 - d) * g * (vals.min(0)[:, None] - alpha * lpn[:, None])

            def closs(p):
                return 0.5 * ((ensemble(p, jnp.concatenate([xc, a], 1)) - y[None]) ** 2
                              ).mean(axis=(1, 2)).sum()
        _apply(adam, params, opt, "critic", jax.grad(closs)(params["critic"]))

        def aloss(p):
            ac, lp_ = act(p, x, k1)
            q = ensemble(params["critic"], jnp.concatenate([xc, ac], 1))
            q = q.mean(axis=(0, 2)) if s.quantiles else q[..., 0].min(0)
            return (alpha * lp_ - q).mean()
        _apply(adam, params, opt, "actor", jax.grad(aloss)(params["actor"]))
        params["critic_t"] = optax.incremental_update(params["critic"], params["critic_t"], tau)
        return params, opt
    # deterministic: dpg (DDPG), td3, ibrl
    an = mlp(params["actor_t"], x, "tanh")
    if s.kind == "td3":
        an = jnp.clip(an + jnp.clip(0.2 * jax.random.normal(k1, an.shape), -0.5, 0.5), -1, 1)
    vals = ensemble(params["critic_t"], jnp.concatenate([xc, an], 1))[..., 0].min(0)
    if s.kind == "ibrl":
        ail = mlp(params["il"], x, "tanh")
        vals = jnp.maximum(vals, ensemble(params["critic_t"], jnp.concatenate([xc, ail], 1)
                                          )[..., 0].min(0))
    y = jnp.clip(r + (1 - d) * g * vals[:, None], -1 / (1 - g), 0)

    def closs(p):
        return ((ensemble(p, jnp.concatenate([xc, a], 1)) - y[None]) ** 2).mean(axis=(1, 2)).sum()
    _apply(adam, params, opt, "critic", jax.grad(closs)(params["critic"]))

    def aloss(p):
        pi = mlp(p, x, "tanh")
        q = ensemble(params["critic"], jnp.concatenate([xc, pi], 1))[..., 0]
        q = q.mean(0) if s.kind == "ibrl" else q[0]
        return -q.mean() + (pi ** 2).mean()

    def delayed(po):  # the actor and both targets (TD3: every second update)
        p, o = dict(po[0]), dict(po[1])
        _apply(adam, p, o, "actor", jax.grad(aloss)(p["actor"]))
        p["actor_t"] = optax.incremental_update(p["actor"], p["actor_t"], tau)
        p["critic_t"] = optax.incremental_update(p["critic"], p["critic_t"], tau)
        return p, o
    if s.kind == "td3":
        return jax.lax.cond(i % 2 == 1, delayed, lambda po: po, (params, opt))
    return delayed((params, opt))


def flops(shape: Shape) -> float:
    """XLA's count of the floating-point operations of one update."""
    params, opt, batch, _, step = make(shape)
    one = jax.tree_util.tree_map(lambda v: v[0], batch)
    cost = step.lower(params, opt, one, jax.random.PRNGKey(0)).compile().cost_analysis()
    if isinstance(cost, list):
        cost = cost[0]
    return float(cost.get("flops", float("nan")))
