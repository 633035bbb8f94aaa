"""SAC with HER, its update compiled (`rl.fast`); the stochastic actor-critic step that SAC, its
RLPD ensemble (`rl.rlpd`) and TQC (`rl.tqc`) share.

`stochastic_step` is SB3's `SAC.train` (and sb3-contrib's `TQC.train`) for one batch, in
their order:

1. the actor's reparameterised action and log-likelihood at s (ε₁ ~ N(0, 1));
2. the entropy coefficient: α = exp(log α) as it is *before* its own Adam step on
   −mean(log α · (log π + H̄)), H̄ = −dim(A) (SB3's `ent_coef="auto"`);
3. the target at s′ (ε₂): SAC min_e Q′_e(s′, a′) − α log π(a′|s′) — over a random `pair`
   of an ensemble (RLPD); TQC every target critic's quantiles pooled, sorted, the top
   `drop` per critic dropped, minus α log π — then r + (1 − done)·γ·(…);
4. the critics: SAC ½ Σ_e MSE(Q_e(s, a), y), TQC the quantile Huber loss; one Adam step;
5. the actor on the *updated* critics: mean(α log π − min_e Q_e(s, π)) (TQC: the mean
   over critics and quantiles); one Adam step;
6. the target critics' Polyak step (`target_update_interval` 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3 import SAC

from vgpa_cli.rl import nets as N
from vgpa_cli.rl.dpg import extractor_keys, set_learning_rate
from vgpa_cli.rl.fast import CompiledUpdate, Net, Optimiser, TorchState, features
from vgpa_cli.rl.her import HerBuffer
from vgpa_cli.rl.jaxrt import jax, jnp, lax


@dataclass(frozen=True)
class StochasticConf:
    latent: N.Spec
    """The actor's latent MLP (`Actor.latent_pi`); its μ and log σ heads follow in params."""
    critic: N.Spec
    actor_keys: tuple[str, ...]
    critic_keys: tuple[str, ...]
    gamma: float
    tau: float
    actor_adam: N.AdamConf
    critic_adam: N.AdamConf
    ent_adam: N.AdamConf | None
    """None: a fixed α (`fixed_alpha`)."""
    target_entropy: float = 0.0
    fixed_alpha: float = 0.0
    pair: int = 0
    """SAC: the target's minimum over a random subset of this many critics (0: all)."""
    quantiles: int = 0
    """TQC: quantiles per critic (0: SAC's scalar critics)."""
    drop: int = 0
    """TQC: the top quantiles dropped per critic from the pooled target."""


def policy(conf: StochasticConf, params, x, eps):
    mu, log_std = N.gaussian_head(conf.latent, params, x)
    return N.squashed_sample(mu, log_std, eps)


def quantile_huber(current, target):
    """sb3-contrib's `quantile_huber_loss(…, sum_over_quantiles=False)`: current (B, C, Q),
    target (B, 1, Qt)."""
    q = current.shape[-1]
    tau = ((jnp.arange(q, dtype=jnp.float32) + 0.5) / q).reshape(1, 1, -1, 1)
    delta = target[:, :, None, :] - current[..., None]
    a = jnp.abs(delta)
    huber = jnp.where(a > 1.0, a - 0.5, 0.5 * delta ** 2)
    return (jnp.abs(tau - lax.stop_gradient((delta < 0).astype(jnp.float32))) * huber).mean()


def _values(conf: StochasticConf, params, xc, a):
    """SAC: (B, E) values; TQC: (B, C, Q) quantiles."""
    out = N.stack_forward(conf.critic, params, jnp.concatenate([xc, a], axis=-1))
    return out.transpose(1, 0, 2) if conf.quantiles else out[..., 0].T


def stochastic_step(conf: StochasticConf, st, mb, hyper, i):
    P, O = st["params"], st["opt"]
    key, k1, k2, k3 = jax().random.split(st["key"], 4)
    xa, xc = features(mb["obs"], conf.actor_keys), features(mb["obs"], conf.critic_keys)
    na, nc = features(mb["next_obs"], conf.actor_keys), features(mb["next_obs"], conf.critic_keys)
    a, r, done = mb["actions"], mb["rewards"], mb["dones"]
    eps1 = jax().random.normal(k1, a.shape)
    eps2 = jax().random.normal(k2, a.shape)
    actor = N.member(P["actor"])

    # 1–2. the actor's action at s; α, then its own step
    _, logp = policy(conf, actor, xa, eps1)
    new = {}
    if conf.ent_adam is not None:
        log_alpha = N.member(P["ent"])[0]
        alpha = jnp.exp(log_alpha)[0]
        g = [-(lax.stop_gradient(logp) + conf.target_entropy).mean().reshape(1)[None]]
        oe = O["ent"]
        ent, m, v, step = N.adam(conf.ent_adam, P["ent"], g, oe["m"]["ent"], oe["v"]["ent"],
                                 oe["step"], hyper["lr_ent"])
        new["ent"] = (ent, {"m": {"ent": m}, "v": {"ent": v}, "step": step})
    else:
        alpha = jnp.asarray(conf.fixed_alpha, jnp.float32)

    # 3. the target
    a_next, logp_next = policy(conf, actor, na, eps2)
    q_next = _values(conf, P["critic_t"], nc, a_next)
    if conf.quantiles:
        pooled = jnp.sort(q_next.reshape(q_next.shape[0], -1), axis=1)
        keep = pooled.shape[1] - conf.drop * q_next.shape[1]
        y = r + (1.0 - done) * conf.gamma * (pooled[:, :keep] - alpha * logp_next[:, None])
        y = y[:, None, :]
    else:
        if conf.pair and q_next.shape[1] > conf.pair:
            q_next = q_next[:, jax().random.permutation(k3, q_next.shape[1])[:conf.pair]]
        q_next = q_next.min(axis=1, keepdims=True) - alpha * logp_next[:, None]
        y = r + (1.0 - done) * conf.gamma * q_next
    y = lax.stop_gradient(y)

    # 4. the critics
    def critic_loss(cp):
        q = _values(conf, cp, xc, a)
        if conf.quantiles:
            return quantile_huber(q, y)
        return 0.5 * ((q - y) ** 2).mean(axis=0).sum()

    c_loss, g = jax().value_and_grad(critic_loss)(P["critic"])
    oc = O["critic"]
    critic, m, v, step = N.adam(conf.critic_adam, P["critic"], g, oc["m"]["critic"],
                                oc["v"]["critic"], oc["step"], hyper["lr_critic"])
    O = {**O, "critic": {"m": {"critic": m}, "v": {"critic": v}, "step": step}}

    # 5. the actor, on the updated critics
    def actor_loss(ap):
        a_pi, lp = policy(conf, N.member(ap), xa, eps1)
        q = _values(conf, critic, xc, a_pi)
        q = q.mean(axis=2).mean(axis=1, keepdims=True) if conf.quantiles \
            else q.min(axis=1, keepdims=True)
        return (alpha * lp[:, None] - q).mean()

    a_loss, g = jax().value_and_grad(actor_loss)(P["actor"])
    oa = O["actor"]
    actor_p, m, v, step = N.adam(conf.actor_adam, P["actor"], g, oa["m"]["actor"],
                                 oa["v"]["actor"], oa["step"], hyper["lr_actor"])
    O = {**O, "actor": {"m": {"actor": m}, "v": {"actor": v}, "step": step}}
    P = {**P, "actor": actor_p, "critic": critic,
         "critic_t": N.polyak(P["critic_t"], critic, conf.tau)}   # 6.
    if "ent" in new:
        P["ent"], O["ent"] = new["ent"]
    return ({**st, "params": P, "opt": O, "key": key},
            {"last_critic_loss": c_loss, "last_actor_loss": a_loss, "last_alpha": alpha})


def noises(key, shape) -> tuple[Any, Any, Any]:
    """The draws `stochastic_step` makes from its key at one step: (ε₁, ε₂, the pair key),
    for a reference to use the same numbers."""
    key, k1, k2, k3 = jax().random.split(key, 4)
    return (np.asarray(jax().random.normal(k1, shape)), np.asarray(jax().random.normal(k2, shape)),
            k3, key)


class CompiledStochastic:
    """The compiled update for an SB3 SAC (or sb3-contrib TQC) model; a subclass names its
    critic's form in `stochastic_options`."""

    _compiled = None
    _compiled_for: tuple = ()
    update_key: np.ndarray | None = None

    def stochastic_options(self) -> dict:
        return {}

    def _torch_state(self) -> TorchState:
        actor = self.actor
        latent_spec, latent = N.read(actor.latent_pi)
        heads = [actor.mu.weight, actor.mu.bias, actor.log_std.weight, actor.log_std.bias]
        nets = {"actor": Net(latent_spec, [[*latent, *heads]]),
                "critic": Net.of(*self.critic.q_networks),
                "critic_t": Net.of(*self.critic_target.q_networks)}
        opts = {"actor": Optimiser(actor.optimizer, ("actor",)),
                "critic": Optimiser(self.critic.optimizer, ("critic",))}
        if self.ent_coef_optimizer is not None:
            nets["ent"] = Net.raw(self.log_ent_coef)
            opts["ent"] = Optimiser(self.ent_coef_optimizer, ("ent",))
        return TorchState(nets, opts)

    def compiled(self) -> CompiledUpdate:
        sig = (tuple(id(t) for t in self.policy.parameters()), id(self.log_ent_coef),
               tuple(sorted(self.stochastic_options().items())))
        if self._compiled is None or sig != self._compiled_for:
            if self.target_update_interval != 1 or self.use_sde:
                raise ValueError("the compiled SAC updates every target at every step, no gSDE")
            ts = self._torch_state()
            auto = self.ent_coef_optimizer is not None
            conf = StochasticConf(
                latent=ts.nets["actor"].spec, critic=ts.nets["critic"].spec,
                actor_keys=extractor_keys(self.actor.features_extractor),
                critic_keys=extractor_keys(self.critic.features_extractor),
                gamma=float(self.gamma), tau=float(self.tau),
                actor_adam=ts.conf("actor"), critic_adam=ts.conf("critic"),
                ent_adam=ts.conf("ent") if auto else None,
                target_entropy=float(self.target_entropy) if auto else 0.0,
                fixed_alpha=0.0 if auto else float(self.ent_coef_tensor.item()),
                **self.stochastic_options())
            self._compiled = CompiledUpdate(ts, stochastic_step, conf, int(self.seed or 0) + 9173)
            if self.update_key is not None:
                self._compiled.set_key_state(self.update_key)
            self._compiled_for = sig
        return self._compiled

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if gradient_steps <= 0:
            return
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        set_learning_rate(self, optimizers)
        update = self.compiled()
        def batch(k: int) -> dict:
            return {"packed": self.replay_buffer.sample_steps(k, batch_size)["packed"]}
        hyper = {"lr_actor": self.actor.optimizer.param_groups[0]["lr"],
                 "lr_critic": self.critic.optimizer.param_groups[0]["lr"],
                 "lr_ent": (self.ent_coef_optimizer.param_groups[0]["lr"]
                            if self.ent_coef_optimizer is not None else 0.0)}
        update(batch, gradient_steps, hyper, self.replay_buffer.columns)
        self._n_updates += gradient_steps
        self.update_key = update.key_state()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_compiled", "_compiled_for"]  # type: ignore[misc]

    def _setup_model(self) -> None:
        super()._setup_model()  # type: ignore[misc]
        if isinstance(self.replay_buffer, HerBuffer):
            self.replay_buffer.seed(int(self.seed or 0) + 4242)


class CompiledSAC(CompiledStochastic, SAC):
    """SB3's SAC, its update compiled; with `target_pair` set, an ensemble's target takes the
    minimum over that many critics drawn at random each update (`rl.rlpd`)."""

    target_pair = 0

    def stochastic_options(self) -> dict:
        return {"pair": int(self.target_pair or 0)}
