"""The push bench's reward-learning arms: π_push trained by an RL learner of `rl/` on the
bench's trials, from scratch or from an imitation start (the fine-tuning arms).

- `ddpg` — the paper's learner: SB3 DDPG + HER (`future`) through PAES (`rl.ddpg.PaesDDPG`,
  the asymmetric actor-critic of `methods.vgpa.build.build_low`), PAES's S the greedy push
  success on the validation scenes every `Bench.validate_every` trials (the `best` guide
  needs the full loop's snapshots: γ = 0 here); `ddpg-nopaes` — a fixed Gaussian instead;
- `tqc` — sb3-contrib's TQC + HER (`rl.tqc`), `sac-rlpd` — SAC + HER with RLPD's critics
  (`rl.rlpd`), both reward only;
- `bc-ddpg`, `dagger-ddpg` — the expert's demonstrations (or DAgger) first, the critic
  fitted to the expert's transitions, then DDPGfD (`methods.imitation.demo.DemoDDPG`);
- the fine-tuning arms (`FINE_TUNE`: IBRL, RLPD's recipe, a residual; `rl.ibrl`) from a
  saved imitation start (`Bench.start`).

Every arm rolls its training trials out `COLLECT` at a time with one policy — here and in
the arm's twin (`evaluation.parallel.Twin`, told the model's weights first), each trial
drawing its exploration from its own seed (`methods.imitation.collect.explore`) — then
stores them and updates in their order: the same trials and updates on one core or two.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.options import OptionEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.parallel import Twin, in_worker, resolve_workers, trial_map, twin_map
from vgpa_cli.methods.imitation.bc import LabelSet, actor_fn, bc_fit, pretrain_critic
from vgpa_cli.methods.imitation.bench import Bench
from vgpa_cli.methods.imitation.collect import explore as _explore
from vgpa_cli.methods.imitation.dagger import (
    demo_buffer, expert_transitions, push_rollout, run_bench_dagger,
)
from vgpa_cli.methods.vgpa.build import build_low, schedule_for
from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.rl.her import HerBuffer
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.teachers.bench_trial import MAX_PUSHES, PUSH_CAP, PushPolicy, actor_policy, push_trial
from vgpa_cli.training.contract import ema, validation_seed
from vgpa_cli.training.methods import method

FINE_TUNE: dict[str, dict[str, bool]] = {
    "ibrl": {"ibrl": True},
    "rlpd": {"rlpd": True},
    "residual": {"residual": True},
    "ibrl-rlpd": {"ibrl": True, "rlpd": True},
}
"""Reward fine-tuning from a saved imitation start (`rl.ibrl`): which of IBRL's
actor choice, RLPD's recipe and a residual policy each arm uses."""

TQC_ARMS = ("tqc", "tqc-zoo", "tqc-ddpg")
RL_ARMS = ("ddpg", "ddpg-nopaes", "td3", "sac-rlpd", "bc-ddpg", "dagger-ddpg", *TQC_ARMS)
"""The arms that learn π_push by reward from scratch (`rl_push`; the fine-tuning arms start
from an imitation start)."""
STOCHASTIC = (*TQC_ARMS, "sac-rlpd")  # SB3's stochastic actors (greedy: the mean; no PAES)

RLPD_CRITICS = 5
"""RLPD's critic ensemble here (theirs: 10) ..."""

RLPD_UPDATE_RATIO = 2.0
"""... and its gradient steps per env step (theirs: 20; here 4× the default 0.5): two cores
and a wall-clock budget, so more updates mean fewer trials."""

COLLECT = 2
"""Training trials an RL arm rolls out with one policy before its updates (one per core
here): fixed, so the trials and updates are the same for any number of workers."""

DEMO_SECONDS = 0.15
"""Share of the `bc-ddpg` budget spent recording the expert's demonstrations."""

DAGGER_SECONDS = 0.4
"""Share of the `dagger-ddpg` budget spent in DAgger before the RL fine-tuning."""


def _option_vec_env(bench: Bench) -> DummyVecEnv:
    """HER computes rewards through an env: the option env's `compute_reward` (Eqs. 8–10 or
    the chain box, on unscaled goals)."""
    opt = OptionEnv(bench.env, push_cap=bench.cfg.low.push_cap, grasp_cap=bench.cfg.low.grasp_cap)
    return DummyVecEnv([lambda: opt])


def tqc_settings(arm: str, cfg) -> dict | None:
    """The TQC arms' settings: `tqc` the bench's first (`rl.tqc.LADDER`), `tqc-zoo`
    rl-zoo3's FetchPush ones, `tqc-ddpg` DDPG's own nets, γ, batch, τ and learning rate (the
    one change from `ddpg` is then the learner)."""
    from vgpa_cli.rl.tqc import LADDER, RL_ZOO_PUSH

    if arm == "tqc-ddpg":
        return {"net_arch": tuple(cfg.low.net), "gamma": cfg.low.gamma, "tau": cfg.low.tau,
                "batch_size": cfg.low.batch_size, "learning_rate": cfg.low.lr,
                "n_sampled_goal": cfg.low.n_sampled_goal}
    return {"tqc": LADDER, "tqc-zoo": RL_ZOO_PUSH}[arm]


def _rl_model(arm: str, bench: Bench, vec_env: DummyVecEnv):
    cfg = bench.cfg
    if arm in TQC_ARMS:
        try:
            from vgpa_cli.rl.tqc import build_tqc
        except ImportError:
            raise VgpaError("the TQC arms need sb3-contrib (pip install -e '.[contrib]')") \
                from None
        return build_tqc(cfg, vec_env, tqc_settings(arm, cfg))
    if arm == "td3":  # DDPG's nets, γ and PAES; TD3's critic (rl.td3)
        from vgpa_cli.rl.td3 import PaesTD3

        cfg = cfg.replace(paes={"guide": "none"})
        return build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0]), PaesTD3)
    if arm == "sac-rlpd":
        from vgpa_cli.rl.rlpd import build_sac_rlpd

        return build_sac_rlpd(cfg, vec_env)
    cfg = cfg.replace(paes={"guide": "none"})
    if arm in FINE_TUNE:
        return _fine_tune_model(FINE_TUNE[arm], bench, vec_env)
    if arm in ("bc-ddpg", "dagger-ddpg"):  # DDPGfD: the expert's transitions in every batch
        from vgpa_cli.methods.imitation.demo import DemoDDPG

        return build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0]), DemoDDPG,
                         demo_batch=cfg.low.demo_batch)
    model = build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0]))
    if arm in ("ddpg", "ddpg-nopaes"):  # whatever the bench's method: the arm says
        model.paes = arm == "ddpg"
    return model


def _fine_tune_model(spec: dict[str, bool], bench: Bench, vec_env: DummyVecEnv):
    """A `FineTuneDDPG` on the start's actor: IBRL's frozen copy, RLPD's ensemble with
    LayerNorm and half of each batch from the start's expert transitions, or the residual
    head; the critics fitted to the expert's transitions first."""
    from vgpa_cli.rl.ibrl import FineTuneDDPG, FineTunePolicy

    cfg = bench.cfg
    rlpd = spec.get("rlpd", False)
    model = FineTuneDDPG(
        FineTunePolicy, vec_env, learning_rate=cfg.low.lr, buffer_size=cfg.low.buffer_size,
        learning_starts=cfg.low.learning_starts, batch_size=cfg.low.batch_size, tau=cfg.low.tau,
        gamma=cfg.low.gamma, train_freq=1, gradient_steps=1,
        replay_buffer_class=HerBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=cfg.low.n_sampled_goal,
                                  goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=list(cfg.low.net), layer_norm=rlpd,
                           n_critics=RLPD_CRITICS if rlpd else 2),
        seed=cfg.seed, verbose=0, device="cpu", stage=R.PUSH, paes=method(cfg.method).paes,
        schedule=schedule_for(cfg, [0.0, 0.0]), kappa=cfg.paes.kappa, plain_sigma=cfg.low.gaussian_sigma,
        explore_seed=cfg.seed + 1, demo_batch=cfg.low.batch_size // 2, anchor=bench.anchor)
    model = sb3.silence(model)
    model.start_from(bench.start["actor"], ibrl=spec.get("ibrl", False),
                     residual=spec.get("residual", False))
    own = expert_transitions(bench.start["labels"])
    loss = pretrain_critic(model, LabelSet.from_arrays(own), steps=2000,
                           batch_size=cfg.low.batch_size)
    if rlpd:  # symmetric sampling: half of every batch the expert's own transitions
        model.demos = demo_buffer(own)
        model.demo_rng = np.random.default_rng(cfg.seed + 100)
    model.update_ratio = RLPD_UPDATE_RATIO if rlpd else cfg.low.update_ratio
    bench.note(phase="start", demos=len(own["actions"]), critic_loss=loss)
    return model


def _greedy(arm: str, model) -> PushPolicy:
    if arm in STOCHASTIC:
        def act(obs):
            with th.no_grad():
                x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
                return model.actor(x, deterministic=True).numpy().reshape(-1)
        return actor_policy(act)
    if arm in FINE_TUNE:  # IBRL's choice between the actors, or the (residual) actor
        return actor_policy(model.actor_action)
    return actor_policy(actor_fn(model))


def fine_tune_push(arm: str, bench: Bench, trials: int):
    """A fine-tuning arm for a fixed number of training trials (a run's reproducible budget,
    where the bench gives wall time): the fine-tuned model (`bench.start` is its start)."""
    if arm not in FINE_TUNE:
        raise VgpaError(f"unknown push fine-tuning '{arm}' ({', '.join(FINE_TUNE)})")
    return _rl(arm, bench, float("inf"), max_trials=bench.trials + trials)


def rl_push(arm: str, bench: Bench, max_steps: int) -> tuple[PushPolicy, Any]:
    """An RL arm for `max_steps` push steps of training trials in all (the last one cut
    where the budget ends), whatever the wall time: its greedy policy and its model."""
    if arm not in RL_ARMS:
        raise VgpaError(f"`{arm}` is not a reward-only RL arm")
    model = _rl(arm, bench, float("inf"), max_steps=max_steps)
    return _greedy(arm, model), model


def _rl(arm: str, bench: Bench, deadline: float, max_trials: int | None = None,
        max_steps: int | None = None):
    cfg = bench.cfg
    vec_env = _option_vec_env(bench)
    model = _rl_model(arm, bench, vec_env)
    if arm in ("bc-ddpg", "dagger-ddpg"):
        _start_from_demonstrations(model, bench, deadline, dagger=arm == "dagger-ddpg")
    success = 0.0
    if arm in FINE_TUNE:  # exploration as PAES sets it for the start's own success
        success = bench.validate(_greedy(arm, model))["reached"]
        model.schedule = schedule_for(cfg.replace(paes={"guide": "none"}), [success, 0.0])
    twin = Twin((bench, model)) if resolve_workers(bench.workers) > 1 and not in_worker() \
        else None  # the second core's env, for the whole arm
    try:
        return _rl_rounds(arm, bench, model, twin, deadline, max_trials, max_steps, success)
    finally:
        if twin is not None:
            twin.close()


def _explore_job(ctx, scenario: Scenario, seed: int, left: int | None):
    return _explore(ctx[0], ctx[1], scenario, seed, left)


def _acting_job(ctx, state: dict) -> None:
    sb3.load_acting_state(ctx[1], state)


def _greedy_job(ctx, arm: str, scenario: Scenario, swallow: bool):
    bench, model = ctx
    return push_trial(bench.env, scenario, validation_seed(scenario), _greedy(arm, model),
                      swallow=swallow)


def _rl_rounds(arm: str, bench: Bench, model, twin: Twin | None, deadline: float,
               max_trials: int | None, max_steps: int | None, success: float):
    """`_rl`'s rounds: `COLLECT` exploring trials with one policy (here and in the twin,
    which is told the model's weights first), then their updates in order; a greedy
    validation every `Bench.validate_every` trials."""
    cfg = bench.cfg
    updates = getattr(model, "update_ratio", cfg.low.update_ratio)
    sent: dict = {}

    def synced() -> Twin | None:
        if twin is not None:
            twin.submit(_acting_job, sb3.acting_state(model, sent))
            twin.result()
        return twin

    def trials_of(swallow: bool) -> list:
        return twin_map(synced(), (bench, model), _greedy_job,
                        [(arm, s, swallow) for s in bench.val])

    bench.trials_of = trials_of if twin is not None else None
    try:
        return _rounds(arm, bench, model, twin, synced, deadline, max_trials, max_steps,
                       success, updates)
    finally:
        bench.trials_of = None


def _rounds(arm, bench, model, twin, synced, deadline, max_trials, max_steps, success,
            updates):
    """The rounds of `_rl_rounds`, its twin set up (`synced` tells it the weights)."""
    cfg = bench.cfg
    while (time.perf_counter() < deadline and (max_trials is None or bench.trials < max_trials)
           and (max_steps is None or bench.push_steps < max_steps)):
        n = COLLECT if max_trials is None else min(COLLECT, max_trials - bench.trials)
        left = None if max_steps is None else max_steps - bench.push_steps
        if left is not None and left < n * MAX_PUSHES * PUSH_CAP:
            n = 1  # the budget's end: one trial at a time, cut where the budget ends
        jobs = [(bench.scene(), bench.seed(), left) for _ in range(n)]
        before = bench.trials
        trials = (twin_map(synced(), (bench, model), _explore_job, jobs) if twin and n > 1
                  else trial_map(lambda job: _explore(bench, model, *job), jobs, 1))
        for trial in trials:
            for obs, next_obs, action, reward, over, timeout in trial.steps:
                sb3.store_transition(model, obs, next_obs, action[None], reward, over,
                                     {"TimeLimit.truncated": timeout})
            trial.add_counts(model)
            bench.trials += 1
            bench.push_steps += len(trial.steps)
            bench.touched += int(trial.touched)
            if trial.steps:
                sb3.train_after_episode(model, len(trial.steps), updates, cfg.low.batch_size,
                                        cfg.low.learning_starts)
        if bench.trials // bench.validate_every > before // bench.validate_every:
            val = bench.validate(_greedy(arm, model), swallow=bench.swallow_curve)
            success = ema(success, val["reached"], cfg.run.ema_beta)
            if arm not in STOCHASTIC:
                model.schedule = schedule_for(cfg.replace(paes={"guide": "none"}),
                                              [success, 0.0])
            bench.note(reached=val["reached"], in_set=val["in_set"], s_push=success,
                       **({"harvest": val["harvest"]} if "harvest" in val else {}))
    return model


def _start_from_demonstrations(model, bench: Bench, deadline: float, dagger: bool) -> None:
    """`bc-ddpg`: the expert's demonstrations (a share of the budget) and the actor cloned
    from them; `dagger-ddpg`: DAgger instead (a larger share). Then the critic evaluated on
    the expert's own transitions, which become the model's demo buffer (DDPGfD)."""
    budget = deadline - time.perf_counter()
    if dagger:
        labels = run_bench_dagger(model, bench, time.perf_counter() + DAGGER_SECONDS * budget)
        loss = float("nan")
    else:
        labels = LabelSet()
        push_rollout(bench.env, bench.world, bench.scenes, 10_000, bench.rng,
                     deadline=time.perf_counter() + DEMO_SECONDS * budget)(None, 1.0, labels)
        bench.push_steps += len(labels)
        loss = bc_fit(model, labels, epochs=30, rng=bench.rng)
    own = expert_transitions(labels.arrays())
    demos = LabelSet.from_arrays(own)
    closs = pretrain_critic(model, demos, steps=2000, batch_size=bench.cfg.low.batch_size)
    model.demos = demo_buffer(own)
    model.demo_rng = np.random.default_rng(bench.cfg.seed + 100)
    val = bench.validate(_greedy("bc-ddpg", model))
    bench.note(phase="demonstrations", labels=len(labels), demos=len(demos), bc_loss=loss,
               critic_loss=closs, reached=val["reached"], in_set=val["in_set"])


# ---------------------------------------------------------------------------- DAgger
