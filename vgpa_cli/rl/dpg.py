"""The deterministic actor-critic gradient step that DDPG, TD3 and the IBRL fine-tuning share
(as SB3's `common/` holds what its algorithms share): one pure function, `dpg_step`, whose
static `DpgConf` says which of them it is, compiled by `rl.fast`.

Per step, in this order (each the torch code it replaced, kept as the reference in
`tests/reference_updates.py`):

1. the target: y = r + (1 − done)·γ·Q′(s′, a′), a′ the target actor's action (TD3: plus
   clipped Gaussian noise), Q′ the minimum over the target critics (an ensemble of more
   than two: over a random pair, REDQ; IBRL: the larger of that value for the RL target
   actor's a′ and for the frozen imitation actor's), clipped to [−1/(1 − γ), 0] (the HER
   paper's DDPG: the rewards are 0/−1);
2. the critics: Σ_e MSE(Q_e(s, a), y), one Adam step; their targets' Polyak step (TD3:
   every `policy_delay` updates);
3. the actor (when it learns: every `policy_delay` updates, and for a fine-tuning once its
   critic has warmed up): −Q(s, π(s)) (DDPG, TD3: the first critic; a fine-tuning: the
   critics' mean) + the action penalty, or TD3+BC's anchor to the start's action; with
   demonstrations the Q-filtered behaviour cloning of `methods.imitation.demo`; one Adam
   step and the target actor's Polyak step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpa_cli.rl import nets as N
from vgpa_cli.rl.fast import features
from vgpa_cli.rl.her import HerBuffer
from vgpa_cli.rl.jaxrt import jax, jnp, lax

PRM_LOSS_WEIGHT = 0.001
"""Weight of the policy-gradient term with demonstrations (openai/baselines' `prm_loss_weight`)."""
AUX_LOSS_WEIGHT = 0.0078
"""Weight of the Q-filtered behaviour-cloning term (baselines' `aux_loss_weight`)."""


@dataclass(frozen=True)
class DpgConf:
    actor: N.Spec
    """The actor's head (`Actor.mu`); with `residual`, the residual's (its tanh applied here)."""
    critic: N.Spec
    actor_keys: tuple[str, ...]
    critic_keys: tuple[str, ...]
    gamma: float
    tau: float
    actor_adam: N.AdamConf
    critic_adam: N.AdamConf
    action_l2: float = 0.0
    clip_target: bool = True
    q_pi: str = "first"
    """Which value the actor climbs: `first` (SB3's `q1_forward`) or `mean` (of the critics)."""
    pair: int = 0
    """Target minimum over a random subset of this many critics (0: over all of them)."""
    policy_delay: int = 1
    target_noise: float = 0.0
    noise_clip: float = 0.5
    anchor: float = 0.0
    """TD3+BC's λ: the actor's loss `rl.dpg.anchor_loss` (0: off)."""
    ibrl: bool = False
    """IBRL's target: the better of the RL and the frozen imitation actor's proposal."""
    residual: float = 0.0
    """A residual actor's scale: a = clip(base(s) + scale·tanh(res(s)), −1, 1) (0: plain)."""
    base: N.Spec | None = None
    """The residual's frozen base (the imitation actor's head; also the spec of `start`)."""
    demo_rows: int = 0
    """The batch's last rows that are demonstrations (`DemoDDPG`)."""
    bc: bool = False
    """Q-filtered behaviour cloning on the demonstration rows (`DemoDDPG`'s actor loss)."""
    gated: bool = False
    """The actor learns only where `hyper["actor_learns"]` says (a fine-tuning's critic
    warm-up); otherwise at every `policy_delay`-th step."""


def actor_forward(conf: DpgConf, p, name: str, x):
    """The actor `name` (`actor`, `actor_t`, `il`, `start`) on features x (B, in)."""
    net = N.member(p[name])
    if conf.residual and name in ("actor", "actor_t"):
        base = lax.stop_gradient(N.forward(conf.base, N.member(p["base"]), x))
        return jnp.clip(base + conf.residual * jnp.tanh(N.forward(conf.actor, net, x)), -1.0, 1.0)
    return N.forward(conf.base if conf.residual else conf.actor, net, x)


def critics(conf: DpgConf, params, xc, a):
    """Every critic's Q(s, a): (B, E)."""
    return N.stack_forward(conf.critic, params, jnp.concatenate([xc, a], axis=-1))[..., 0].T


def pair_min(q, key, pair: int):
    """REDQ's target value (B, 1): the minimum over `pair` of the ensemble's values (B, E)
    drawn at random (a permutation of the key), over all of them when E ≤ `pair` or
    `pair` is 0."""
    if pair and q.shape[1] > pair:
        q = q[:, jax().random.permutation(key, q.shape[1])[:pair]]
    return q.min(axis=1, keepdims=True)


def target_min(conf: DpgConf, q, key):
    """The target's pessimistic value (B, 1): over all critics, or a random `pair` of them."""
    return pair_min(q, key, conf.pair)


def anchor_loss(q_pi, pi, a_start, lam: float):
    """TD3+BC's actor loss with the start's action as the anchor (`finetune.anchor_loss`)."""
    scale = jnp.maximum(lax.stop_gradient(jnp.abs(q_pi).mean()), 1e-6)
    return -lam * q_pi.mean() / scale + ((pi - a_start) ** 2).sum(axis=1).mean()


def dpg_step(conf: DpgConf, st, mb, hyper, i):
    P, O = st["params"], st["opt"]
    key, k_noise, k_rl, k_il = jax().random.split(st["key"], 4)
    xa, xc = features(mb["obs"], conf.actor_keys), features(mb["obs"], conf.critic_keys)
    na, nc = features(mb["next_obs"], conf.actor_keys), features(mb["next_obs"], conf.critic_keys)
    a, r, done = mb["actions"], mb["rewards"], mb["dones"]
    n_update = hyper["n0"] + i + 1  # SB3 counts the update before it runs it
    due = (n_update % conf.policy_delay) == 0 if conf.policy_delay > 1 else True

    # 1. the target
    a_next = actor_forward(conf, P, "actor_t", na)
    if conf.target_noise:
        noise = jnp.clip(conf.target_noise * jax().random.normal(k_noise, a_next.shape),
                         -conf.noise_clip, conf.noise_clip)
        a_next = jnp.clip(a_next + noise, -1.0, 1.0)
    q_next = target_min(conf, critics(conf, P["critic_t"], nc, a_next), k_rl)
    if conf.ibrl:
        q_il = target_min(conf, critics(conf, P["critic_t"], nc, actor_forward(conf, P, "il", na)),
                          k_il)
        q_next = jnp.maximum(q_il, q_next)
    y = r + (1.0 - done) * conf.gamma * q_next
    if conf.clip_target:
        y = jnp.clip(y, -1.0 / (1.0 - conf.gamma), 0.0)

    # 2. the critics
    def critic_loss(cp):
        q = critics(conf, cp, xc, a)
        return ((q - y) ** 2).mean(axis=0).sum()

    c_loss, g = jax().value_and_grad(critic_loss)(P["critic"])
    oc = O["critic"]
    critic, m, v, step = N.adam(conf.critic_adam, P["critic"], g, oc["m"]["critic"],
                                oc["v"]["critic"], oc["step"], hyper["lr_critic"])
    P = {**P, "critic": critic}
    O = {**O, "critic": {"m": {"critic": m}, "v": {"critic": v}, "step": step}}
    if conf.policy_delay > 1:
        P["critic_t"] = lax.cond(due, lambda t: N.polyak(t, critic, conf.tau), lambda t: t,
                                 P["critic_t"])
    else:
        P["critic_t"] = N.polyak(P["critic_t"], critic, conf.tau)

    # 3. the actor
    d = slice(a.shape[0] - conf.demo_rows, a.shape[0])

    def actor_loss(ap):
        pi = actor_forward(conf, {**P, "actor": ap}, "actor", xa)
        q_all = critics(conf, critic, xc, pi)
        q_pi = q_all[:, :1] if conf.q_pi == "first" else q_all.mean(axis=1, keepdims=True)
        rl = -q_pi.mean() + conf.action_l2 * (pi ** 2).mean()
        if conf.anchor > 0:
            a_start = lax.stop_gradient(actor_forward(conf, P, "start", xa))
            rl = anchor_loss(q_pi, pi, a_start, conf.anchor)
        keep = jnp.zeros(())
        if conf.bc and conf.demo_rows:
            q_demo = critics(conf, critic, xc[d], a[d])[:, :1]
            kept = lax.stop_gradient((q_demo > q_pi[d]).astype(jnp.float32))
            bc = (kept * ((pi[d] - a[d]) ** 2).sum(axis=1, keepdims=True)).sum()
            rl = PRM_LOSS_WEIGHT * rl + AUX_LOSS_WEIGHT * bc
            keep = kept.mean()
        return rl, keep

    def learn(args):
        P_, O_ = args
        (loss, keep), g = jax().value_and_grad(actor_loss, has_aux=True)(P_["actor"])
        oa = O_["actor"]
        actor, m, v, step = N.adam(conf.actor_adam, P_["actor"], g, oa["m"]["actor"],
                                   oa["v"]["actor"], oa["step"], hyper["lr_actor"])
        P_ = {**P_, "actor": actor, "actor_t": N.polyak(P_["actor_t"], actor, conf.tau)}
        O_ = {**O_, "actor": {"m": {"actor": m}, "v": {"actor": v}, "step": step}}
        return (P_, O_), (loss, keep, jnp.ones(()))

    def rest(args):
        return args, (jnp.zeros(()), jnp.zeros(()), jnp.zeros(()))

    if conf.policy_delay > 1 or conf.gated:  # a step may skip the actor: branch
        learns = jnp.logical_and(due, hyper["actor_learns"] > 0)
        (P, O), (a_loss, keep, stepped) = lax.cond(learns, learn, rest, (P, O))
    else:  # it learns at every step: no branch for XLA to fuse around (5–10 % faster)
        (P, O), (a_loss, keep, stepped) = learn((P, O))
    return ({**st, "params": P, "opt": O, "key": key},
            {"last_critic_loss": c_loss, "last_actor_loss": a_loss, "bc_keep": keep,
             "actor_steps": stepped})


# ---------------------------------------------------------------------------- SB3 models
def extractor_keys(extractor) -> tuple[str, ...]:
    """The dict keys an SB3 features extractor concatenates, in its order."""
    keys = getattr(extractor, "keys", None)
    if keys is not None:  # rl.asymmetric.KeysExtractor
        return tuple(keys)
    extractors = getattr(extractor, "extractors", None)
    if extractors is not None:  # SB3's CombinedExtractor (Box spaces: flattened, in order)
        return tuple(extractors.keys())
    raise TypeError(f"no compiled form of the features extractor {type(extractor).__name__}")


class CompiledDPG:
    """The compiled update for an SB3 TD3-family model (DDPG, TD3 and their subclasses here):
    `train` samples every step's batch at once from its `HerBuffer` and runs `dpg_step`
    through `rl.fast`. A subclass says which update it is in `dpg_options`, which nets it
    adds in `dpg_nets` and what it reads of the metrics in `after_update`.

    Prior data in every batch: with `demos` set (anything with `sample_steps(n, rows, rng)`,
    e.g. `methods.imitation.demo.DemoBuffer`), each batch's last `demo_batch` rows are drawn
    from it (DDPGfD's demonstrations, RLPD's symmetric sampling)."""

    demos = None
    demo_batch = 0
    demo_rng: np.random.Generator | None = None

    # --- what a subclass may change
    def dpg_options(self, batch_size: int) -> dict:
        """`DpgConf` fields of this algorithm for batches of `batch_size` rows."""
        k = self.demo_rows(batch_size)
        return {"demo_rows": k} if k else {}

    def demo_rows(self, batch_size: int) -> int:
        return min(int(self.demo_batch), batch_size - 1) if self.demos is not None else 0

    def dpg_nets(self) -> dict:
        return {}

    def update_hyper(self) -> dict:
        return {"lr_actor": self.actor.optimizer.param_groups[0]["lr"],
                "lr_critic": self.critic.optimizer.param_groups[0]["lr"],
                "actor_learns": 1.0}

    def training_batches(self, n: int, batch_size: int) -> dict:
        """n batches of `batch_size` packed rows (`{"packed": (n, B, width)}`, laid out by
        the buffer's `columns`): the replay buffer's, then the prior data's `demo_rows`."""
        from vgpa_cli.rl.fast import pack

        k = self.demo_rows(batch_size)
        rows = self.replay_buffer.sample_steps(n, batch_size - k)["packed"]
        if k:
            if self.demo_rng is None:
                self.demo_rng = np.random.default_rng(int(self.seed or 0) + 100)
            demo = pack(self.demos.sample_steps(n, k, self.demo_rng), self.replay_buffer.columns)
            rows = np.concatenate([rows, demo], axis=1)
        return {"packed": rows}

    def after_update(self, metrics: dict[str, float]) -> None:
        pass

    # --- the compiled update
    def _torch_state(self):
        from vgpa_cli.rl.fast import Net, Optimiser, TorchState

        p = self.policy
        heads = {"actor": p.actor.mu, "actor_t": p.actor_target.mu}
        nets = {name: Net.of(getattr(mu, "res", mu)) for name, mu in heads.items()}
        if hasattr(p.actor.mu, "res"):  # a residual actor: its frozen base
            nets["base"] = Net.of(p.actor.mu.base)
        nets["critic"] = Net.of(*p.critic.q_networks)
        nets["critic_t"] = Net.of(*p.critic_target.q_networks)
        nets.update(self.dpg_nets())
        return TorchState(nets, {"actor": Optimiser(p.actor.optimizer, ("actor",)),
                                 "critic": Optimiser(p.critic.optimizer, ("critic",))})

    def _signature(self, options: dict) -> tuple:
        return (tuple(id(t) for t in self.policy.parameters()), id(self.actor.optimizer),
                id(self.critic.optimizer), tuple(sorted(options.items())),
                tuple(id(m) for m in self.dpg_nets().values()))

    def compiled(self, batch_size: int, critic_only: bool = False):
        """The model's `CompiledUpdate` for batches of `batch_size` (made again if its
        modules were replaced); `critic_only`: policy evaluation of the target actor with
        the plain target (no TD3 noise, no ensemble pair, no IBRL: `fit_critic`)."""
        from vgpa_cli.rl.fast import CompiledUpdate

        options = self.dpg_options(batch_size)
        if critic_only:
            options = {k: v for k, v in options.items() if k in ("action_l2", "residual")}
        sig = self._signature(options)
        cache = self.__dict__.setdefault("_compiled", {})
        if sig not in cache:
            if len(cache) > 8:  # modules replaced: the old entries point at dead tensors
                cache.clear()
            ts = self._torch_state()
            residual = hasattr(self.policy.actor.mu, "res")
            base = N.read(self.policy.actor.mu.base)[0] if residual else None
            conf = DpgConf(
                actor=ts.nets["actor"].spec, critic=ts.nets["critic"].spec,
                actor_keys=extractor_keys(self.actor.features_extractor),
                critic_keys=extractor_keys(self.critic.features_extractor),
                gamma=float(self.gamma), tau=float(self.tau),
                actor_adam=ts.conf("actor"), critic_adam=ts.conf("critic"), base=base,
                **options)
            update = CompiledUpdate(ts, dpg_step, conf, int(self.seed or 0) + 9173)
            key = getattr(self, "update_key", None)
            if key is not None and not critic_only:
                update.set_key_state(key)
            cache[sig] = update
        return cache[sig]

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """`gradient_steps` compiled updates (`dpg_step`) on batches sampled at once."""
        if gradient_steps <= 0:
            return
        set_learning_rate(self, [self.actor.optimizer, self.critic.optimizer])
        update = self.compiled(batch_size)
        hyper = {**self.update_hyper(), "n0": float(self._n_updates)}
        metrics = update(lambda k: self.training_batches(k, batch_size), gradient_steps, hyper,
                         self.replay_buffer.columns)
        self._n_updates += gradient_steps
        self.update_key = update.key_state()
        self.after_update(metrics)

    def fit_critic(self, batch: dict, n: int) -> float:
        """n steps of policy evaluation of the target actor on given batches (a dict of
        arrays with leading axes (n, B)): the critic's clipped TD target, its Adam and its
        target's Polyak step, the actor left as it is — a critic fitted to demonstrations
        before reward fine-tuning. The last loss."""
        batch_size = batch["actions"].shape[1]
        update = self.compiled(batch_size, critic_only=True)
        hyper = {**self.update_hyper(), "actor_learns": 0.0, "n0": 0.0}
        return update(batch, n, hyper)["last_critic_loss"]

    def _setup_model(self) -> None:
        super()._setup_model()  # type: ignore[misc]
        if isinstance(self.replay_buffer, HerBuffer):  # its draws follow the model's seed
            self.replay_buffer.seed(int(self.seed or 0) + 4242)

    def _excluded_save_params(self) -> list[str]:
        # the prior data is the run's file, attached again on resume
        return [*super()._excluded_save_params(), "_compiled", "demos"]  # type: ignore[misc]


def set_learning_rate(model, optimizers) -> None:
    """SB3's `_update_learning_rate` without its logger record (our loops keep their own)."""
    from stable_baselines3.common.utils import update_learning_rate

    for opt in optimizers:
        update_learning_rate(opt, model.lr_schedule(model._current_progress_remaining))
