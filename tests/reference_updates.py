"""Plain eager-torch updates: the reference each compiled update (`vgpa_cli.rl.fast`) must
match on the same batches, within float tolerance (tests/test_fast_updates.py).

They are the torch updates the project trained with up to ca376f8 (`PaesDDPG.train`,
`DemoDDPG`'s actor loss, `FineTuneDDPG.train`, DIOL's, behaviour cloning), written as
functions of a model and explicit batches; the stochastic ones (TD3's target noise, SAC's
and TQC's actions, an ensemble's random pair) take the noise the compiled update drew, so
both compute the same function of the same numbers.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

KEYS = ("achieved_goal", "desired_goal", "observation")


def step_batch(batch: dict, i: int) -> dict:
    """Step i of a numpy batch (leading axis n) as torch tensors."""
    t = lambda x: th.as_tensor(np.asarray(x[i]))  # noqa: E731
    return {"obs": {k: t(v) for k, v in batch["obs"].items()},
            "next_obs": {k: t(v) for k, v in batch["next_obs"].items()},
            "actions": t(batch["actions"]), "rewards": t(batch["rewards"]),
            "dones": t(batch["dones"])}


def dpg(model, batch: dict, n: int, *, action_l2: float = 1.0, q_pi: str = "first",
        pairs=None, ibrl_pairs=None, il_actor=None, start_actor=None, anchor: float = 0.0,
        demo_rows: int = 0, bc: bool = False, actor_learns: bool = True,
        policy_delay: int = 1, noise=None, n0: int = 0) -> list[float]:
    """n steps of the deterministic actor-critic update (module doc of `rl.dpg`); `pairs[i]`
    / `ibrl_pairs[i]` the critics the target's minimum takes at step i (None: all),
    `noise[i]` TD3's clipped target noise. Returns the Q-filter's keep share per actor step."""
    from vgpa_cli.rl.dpg import AUX_LOSS_WEIGHT, PRM_LOSS_WEIGHT

    floor = -1.0 / (1.0 - model.gamma)
    kept = []
    for i in range(n):
        b = step_batch(batch, i)
        obs, nxt, a = b["obs"], b["next_obs"], b["actions"]
        due = (n0 + i + 1) % policy_delay == 0
        with th.no_grad():
            a_next = model.actor_target(nxt)
            if noise is not None:
                a_next = (a_next + th.as_tensor(noise[i])).clamp(-1.0, 1.0)
            q = th.cat(model.critic_target(nxt, a_next), dim=1)
            if pairs is not None:
                q = q[:, pairs[i]]
            q_next = q.min(dim=1, keepdim=True)[0]
            if il_actor is not None:
                q = th.cat(model.critic_target(nxt, il_actor(nxt)), dim=1)
                if ibrl_pairs is not None:
                    q = q[:, ibrl_pairs[i]]
                q_next = th.maximum(q.min(dim=1, keepdim=True)[0], q_next)
            y = (b["rewards"] + (1 - b["dones"]) * model.gamma * q_next).clamp(floor, 0.0)
        loss = sum(F.mse_loss(q, y) for q in model.critic(obs, a))
        model.critic.optimizer.zero_grad()
        loss.backward()
        model.critic.optimizer.step()
        if due:
            polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
        if not (due and actor_learns):
            continue
        pi = model.actor(obs)
        qs = th.cat(model.critic(obs, pi), dim=1)
        value = qs[:, :1] if q_pi == "first" else qs.mean(dim=1, keepdim=True)
        rl = (-value).mean() + action_l2 * pi.pow(2).mean()
        if anchor > 0:
            with th.no_grad():
                a_start = start_actor(obs)
            scale = value.abs().mean().detach().clamp_min(1e-6)
            rl = -anchor * value.mean() / scale + (pi - a_start).pow(2).sum(dim=1).mean()
        if bc and demo_rows:
            d = slice(len(a) - demo_rows, len(a))
            with th.no_grad():
                obs_d = {k: v[d] for k, v in obs.items()}
                keep = (model.critic.q1_forward(obs_d, a[d]) > value[d]).float()
            kept.append(float(keep.mean()))
            rl = PRM_LOSS_WEIGHT * rl + AUX_LOSS_WEIGHT * (
                keep * (pi[d] - a[d]).pow(2).sum(dim=1, keepdim=True)).sum()
        model.actor.optimizer.zero_grad()
        rl.backward()
        model.actor.optimizer.step()
        polyak_update(model.actor.parameters(), model.actor_target.parameters(), model.tau)
    return kept


def params(model) -> dict[str, np.ndarray]:
    """Every parameter of a model's policy, and its optimisers' Adam moments."""
    out = {k: v.detach().numpy().copy() for k, v in model.policy.state_dict().items()}
    for name in ("actor", "critic"):
        opt = getattr(model, name).optimizer
        for j, p in enumerate(opt.param_groups[0]["params"]):
            st = opt.state.get(p, {})
            for key in ("exp_avg", "exp_avg_sq"):
                if key in st:
                    out[f"{name}.opt.{j}.{key}"] = st[key].numpy().copy()
    return out


def squashed(actor, obs, eps):
    """SB3's reparameterised squashed-Gaussian action and its log-likelihood, with given ε."""
    mean, log_std, _ = actor.get_action_dist_params(obs)
    std = log_std.exp()
    u = mean + std * th.as_tensor(eps)
    a = th.tanh(u)
    logp = th.distributions.Normal(mean, std).log_prob(u).sum(dim=1)
    return a, logp - th.log(1 - a ** 2 + 1e-6).sum(dim=1)


def stochastic(model, batch: dict, n: int, eps1, eps2, pairs=None, quantiles: bool = False,
               drop: int = 0) -> None:
    """n steps of SB3's SAC (sb3-contrib's TQC with `quantiles`) with the given noise;
    `pairs[i]` the target critics SAC's minimum takes at step i (None: all)."""
    from sb3_contrib.common.utils import quantile_huber_loss
    from stable_baselines3.common.policies import ContinuousCritic

    for i in range(n):
        b = step_batch(batch, i)
        obs, nxt, a = b["obs"], b["next_obs"], b["actions"]
        a_pi, logp = squashed(model.actor, obs, eps1[i])
        logp = logp.reshape(-1, 1)
        ent = th.exp(model.log_ent_coef.detach())
        ent_loss = -(model.log_ent_coef * (logp + model.target_entropy).detach()).mean()
        model.ent_coef_optimizer.zero_grad()
        ent_loss.backward()
        model.ent_coef_optimizer.step()
        with th.no_grad():
            a_n, logp_n = squashed(model.actor, nxt, eps2[i])
            if quantiles:
                nq = model.critic_target(nxt, a_n)
                keep = nq.shape[1] * nq.shape[2] - drop * nq.shape[1]
                nq = th.sort(nq.reshape(len(a), -1))[0][:, :keep]
                y = (b["rewards"] + (1 - b["dones"]) * model.gamma
                     * (nq - ent * logp_n.reshape(-1, 1))).unsqueeze(1)
            else:
                q = th.cat(ContinuousCritic.forward(model.critic_target, nxt, a_n), dim=1)
                if pairs is not None:
                    q = q[:, pairs[i]]
                q = q.min(dim=1, keepdim=True)[0] - ent * logp_n.reshape(-1, 1)
                y = b["rewards"] + (1 - b["dones"]) * model.gamma * q
        if quantiles:
            loss = quantile_huber_loss(model.critic(obs, a), y, sum_over_quantiles=False)
        else:
            loss = 0.5 * sum(F.mse_loss(q, y) for q in model.critic(obs, a))
        model.critic.optimizer.zero_grad()
        loss.backward()
        model.critic.optimizer.step()
        if quantiles:
            q_pi = model.critic(obs, a_pi).mean(dim=2).mean(dim=1, keepdim=True)
        else:
            q_pi = th.cat(model.critic(obs, a_pi), dim=1).min(dim=1, keepdim=True)[0]
        actor_loss = (ent * logp - q_pi).mean()
        model.actor.optimizer.zero_grad()
        actor_loss.backward()
        model.actor.optimizer.step()
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)


def diol(agent, batch: dict, n: int) -> None:
    """n steps of DIOL's torch update on given batches (issue 5's code)."""
    from vgpa_cli.methods.vgpa.diol import diol_target

    for i in range(n):
        b = {k: th.as_tensor(np.asarray(v[i])) for k, v in batch.items()}
        x = th.cat([b["obs"], b["goal"]], dim=1)
        x_next = th.cat([b["next_obs"], b["goal"]], dim=1)
        with th.no_grad():
            y = th.as_tensor(np.asarray(diol_target(
                b["reward"].numpy(), b["done"].numpy(), b["ended"].numpy(),
                b["option"].numpy(), agent.q1_target(x_next).numpy(),
                agent.q2_target(x_next).numpy(), agent.gamma, b["discount"].numpy(),
                b["next_avail"].numpy())))
        option = b["option"].long()
        q1_all, q2_all = agent.q1(x), agent.q2(x)
        loss = sum(F.smooth_l1_loss(q.gather(1, option.view(-1, 1)).squeeze(1), y)
                   for q in (q1_all, q2_all))
        if agent.margin > 0 and bool((b["guided"] > 0).any()):
            g = b["guided"] > 0
            for q in (q1_all, q2_all):
                qg, og, ag = q[g], option[g], b["avail"][g]
                lead = qg + agent.margin * (1.0 - F.one_hot(og, qg.shape[1]).to(qg.dtype))
                lead = lead.masked_fill(ag < 0.5, -1e9)
                loss = loss + (lead.max(dim=1).values
                               - qg.gather(1, og.view(-1, 1)).squeeze(1)).mean()
        agent.optimizer.zero_grad()
        loss.backward()
        agent.optimizer.step()
        polyak_update(list(agent.q1.parameters()) + list(agent.q2.parameters()),
                      list(agent.q1_target.parameters()) + list(agent.q2_target.parameters()),
                      agent.tau)


def bc(model, x: np.ndarray, actions: np.ndarray, orders, lr: float, batch_size: int,
       cosine: bool) -> None:
    """Behaviour cloning as issue 20 wrote it (fresh Adam, per-epoch orders given)."""
    opt = th.optim.Adam(model.actor.mu.parameters(), lr=lr)
    sched = th.optim.lr_scheduler.CosineAnnealingLR(opt, len(orders)) if cosine else None
    for order in orders:
        for i in range(0, len(order), batch_size):
            idx = order[i:i + batch_size]
            loss = F.mse_loss(model.actor.mu(th.as_tensor(x[idx])), th.as_tensor(actions[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
        if sched is not None:
            sched.step()
