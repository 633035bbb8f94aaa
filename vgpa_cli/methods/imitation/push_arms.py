"""The push bench's arms: ways to learn π_push alone within a fixed wall-clock budget (issue 20).

Every arm trains the push on the training suite only, under the vision-guided schedule
(`teachers.bench_trial.push_trial`: push while an obstacle is in the grasp's way, each push
one option execution ended by its perceived sub-goal or its cap), through the run's training
observer, and returns a deterministic `PushPolicy` — a network; no scripted action acts in
it. The world's `task.push_goal` (`band` or `chain`) sets the push's sub-goal, reward and
termination.

- `ddpg` — today's learner: SB3 DDPG + HER (`future`) through PAES (`methods.vgpa.paes.PaesDDPG`,
  the asymmetric actor-critic of `build_low`), PAES's S the greedy push success on 12
  validation scenes every `VALIDATE_EVERY` trials (the `best` guide needs the full loop's
  snapshots: γ = 0 here). Arms (a) `band` and (b) `chain`.
- `bc-ddpg` — (c): demonstrations of the reactive scripted push (`teachers.experts.
  PushExpert`) on the training scenes; the actor cloned from them and the critic pretrained
  on them (policy evaluation of the cloned actor), then the `ddpg` loop with the
  demonstrations kept in every batch and the Q-filtered BC loss (`methods.imitation.demo.DemoDDPG`:
  DDPGfD, Nair et al. 2018).
- `dagger` — (d): DAgger (Ross et al. 2011) against the reactive scripted push, which can be
  asked at any state: iteration i rolls the push out with the expert acting with probability
  0.5^i, labels every visited push state with the expert's action, aggregates, refits; the
  iteration whose policy harvests most on the validation scenes (with the swallow) is kept.
- `dagger-ddpg` — (c) and (d) combined: DAgger for `DAGGER_SECONDS` of the budget, then
  the critic evaluated on the expert's own transitions and the `bc-ddpg` fine-tuning.
- `ddpg-nopaes` — `ddpg` exploring by a fixed Gaussian (σ `gaussian_sigma`), not PAES;
  `sac-rlpd` — SAC + HER, RLPD's critics, no demonstrations (`rl.rlpd`).
- `tqc` — (e): sb3-contrib's TQC + HER, rl-zoo3's FetchPush settings scaled to the budget
  (γ 0.95, lr 1e-3, τ 0.05, 2 critics, 256×256 instead of 512×512×512, batch 256 instead of
  2048). Its policy is sb3-contrib's own `MultiInputPolicy`, whose actor also reads the true
  achieved goal: under the state observer that is the perceived one, which is what the bench
  trains on for this arm.

Arms (c) and (d) use demonstrations: what comes of them is a named method, never `vgpa`.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from vgpa_cli.rl.her import HerBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from vgpa_cli.config import WorldConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.options import OptionEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.parallel import Twin, in_worker, resolve_workers, trial_map, twin_map
from vgpa_cli.methods.imitation.bc import LabelSet, actor_fn, bc_fit, pretrain_critic
from vgpa_cli.methods.imitation.collect import explore as _explore
from vgpa_cli.methods.imitation.dagger import (
    dagger,
    demo_buffer,
    expert_transitions,
    make_teacher,
    push_rollout,
)
from vgpa_cli.methods.vgpa.build import build_low, schedule_for
from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.teachers.bench_trial import (
    MAX_PUSHES, PUSH_CAP, PushPolicy, actor_policy, push_trial,
)
from vgpa_cli.training.build import (
    make_harvest_env,
    pick_scenarios,
    validation_scenarios,
)
from vgpa_cli.training.config import (
    FinetunePart,
    ImitationPart,
    TrainConfig,
)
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
ARMS = ("ddpg", "ddpg-nopaes", "sac-rlpd", "bc-ddpg", "dagger", "dagger-ddpg", "tqc",
        *FINE_TUNE)
STOCHASTIC = ("tqc", "sac-rlpd")  # SB3's stochastic actors (greedy: the mean; no PAES)
ANCHOR = 2.5
"""Every fine-tuning arm's actor is anchored to its start (TD3+BC's λ = 2.5): unanchored,
IBRL's and RLPD's greedy pushes collapsed within 25 trials of the actor's first update
(docs/decisions/teacher.md)."""
RLPD_CRITICS = 5
"""RLPD's critic ensemble here (theirs: 10) ..."""
RLPD_UPDATE_RATIO = 2.0
"""... and its gradient steps per env step (theirs: 20; here 4× the default 0.5): two cores
and a wall-clock budget, so more updates mean fewer trials."""
VALIDATE_EVERY = 25
"""Training trials between two greedy validations (PAES's S; DAgger's model selection)."""
COLLECT = 2
"""Training trials an RL arm rolls out with one policy before its updates (one per core
here): fixed, so the trials and updates are the same for any number of workers."""
DAGGER_TRIALS = 60
"""Trials rolled out per DAgger iteration."""
DAGGER_EPOCHS = 4
"""Epochs of behaviour cloning over the aggregated labels after each DAgger iteration..."""
DAGGER_FINAL_EPOCHS = 60
"""...and of the final fit on all of them, the learning rate annealed (`bc_fit`)."""
DEMO_SECONDS = 0.15
"""Share of the `bc-ddpg` budget spent recording the expert's demonstrations."""
DAGGER_SECONDS = 0.4
"""Share of the `dagger-ddpg` budget spent in DAgger before the RL fine-tuning."""


@dataclass
class Bench:
    """What every arm trains in: the run's config and world, the training scenes (never the
    test split: `pick_scenarios`), 12 scenes of the validation split (every choice an arm
    makes: PAES's S, DAgger's kept iteration), one harvest env."""

    cfg: TrainConfig
    world: WorldConfig
    scenes: list[Scenario]
    val: list[Scenario]
    env: Any
    rng: np.random.Generator
    log: Callable[[str], None] = print
    labels: LabelSet | None = None
    """What an imitation arm learnt from (DAgger's aggregated labels), for a fine-tuning
    start."""
    anchor: float = ANCHOR
    """A fine-tuning arm's TD3+BC weight λ (`rl.dpg.anchor_loss`); 0: plain −Q."""
    start: dict[str, Any] | None = None
    """A fine-tuning arm's imitation start: `actor` (its state dict) and `labels` (the
    expert-labelled steps it was learnt from, `LabelSet.arrays()`)."""
    history: list[dict[str, Any]] = field(default_factory=list)
    trials: int = 0
    push_steps: int = 0
    touched: int = 0  # training trials in which the cup touched an obstacle
    swallow_curve: bool = False  # validate with the scripted swallow too (the harvest)
    validate_every: int = VALIDATE_EVERY  # training trials between two greedy validations
    workers: int | None = None
    """Processes the trials run in (`evaluation.parallel`; None: one per core)."""

    @classmethod
    def make(cls, cfg: TrainConfig, world: WorldConfig,
             log: Callable[[str], None] = print) -> Bench:
        th.set_num_threads(cfg.run.torch_threads)
        scenes = pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios)
        scenes = [s for s in scenes if s.obstacles]
        env = make_harvest_env(cfg, scenes, world)
        env.reset(seed=cfg.seed)
        return cls(cfg, world, scenes, validation_scenarios(cfg, scenes)[0], env,
                   np.random.default_rng(cfg.seed), log)

    def scene(self) -> Scenario:
        return self.scenes[int(self.rng.integers(len(self.scenes)))]

    def seed(self) -> int:
        return int(self.rng.integers(2**31 - 1))

    def validate(self, policy: PushPolicy, swallow: bool = False) -> dict[str, float]:
        """Greedy pushes on the validation scenes (their protocol trial 0): the share that
        reached the sub-goal in the true world, and with `swallow` the harvest."""
        return self.summarise(list(trial_map(
            lambda s: push_trial(self.env, s, validation_seed(s), policy, swallow=swallow),
            self.val, self.workers)), swallow)

    def summarise(self, recs: list, swallow: bool) -> dict[str, float]:
        """`validate`'s figures from its trials' records (wherever they ran)."""
        pushes = sum(r.pushes for r in recs)
        out = {"reached": sum(r.reached_true for r in recs) / pushes if pushes else 0.0,
               "pushes": pushes,
               "in_set": sum(r.handover_in_set for r in recs) / max(1, sum(r.handover
                                                                          for r in recs))}
        if swallow:
            out["harvest"] = sum(r.harvest for r in recs) / len(recs)
        return out

    def note(self, **row: Any) -> None:
        row = {"trials": self.trials, "push_steps": self.push_steps, **row}
        self.history.append(row)
        self.log("  " + "  ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                                  for k, v in row.items()))


PIPELINE_BUDGET = ("dagger", *FINE_TUNE)
"""The arms that can train on the pipeline's own budget (`train_arm` with no `seconds`):
DAgger's `dagger_iterations` × `dagger_trials`, a fine-tuning's `finetune_trials`."""


def train_arm(arm: str, bench: Bench, seconds: float | None = None
              ) -> tuple[PushPolicy, Any, dict[str, Any]]:
    """Train π_push by `arm` for `seconds` of wall time, or (None) on the pipeline's own
    trial budget (`PIPELINE_BUDGET`: reproducible, whatever the machine's load): its greedy
    policy, the SB3 model behind it, and a summary."""
    if arm not in ARMS:
        raise VgpaError(f"unknown push-bench arm '{arm}' ({', '.join(ARMS)})")
    if arm in FINE_TUNE and bench.start is None:
        raise VgpaError(f"the `{arm}` arm fine-tunes a saved imitation start (--start)")
    if seconds is None and arm not in PIPELINE_BUDGET:
        raise VgpaError(f"the `{arm}` arm has no trial budget: give it minutes")
    t0 = time.perf_counter()
    if seconds is None and arm == "dagger":
        model = _dagger(bench, None, iterations=_imitation(bench.cfg).iterations)
    elif seconds is None:
        model = fine_tune_push(arm, bench, _finetune(bench.cfg).trials)
    else:
        deadline = t0 + seconds
        model = (_dagger if arm == "dagger" else lambda b, d: _rl(arm, b, d))(bench, deadline)
    return _greedy(arm, model), model, {
        "arm": arm, "train_s": time.perf_counter() - t0, "trials": bench.trials,
        "push_steps": bench.push_steps, "history": bench.history,
        **({"ibrl_il_share": model.il_share[0] / max(1, model.il_share[1])}
           if arm in FINE_TUNE and FINE_TUNE[arm].get("ibrl") else {})}


def _imitation(cfg: TrainConfig) -> ImitationPart:
    """The config's DAgger settings (a bench config of a method without them: the defaults)."""
    return cfg.start.imitation if cfg.start and cfg.start.imitation else ImitationPart()


def _finetune(cfg: TrainConfig) -> FinetunePart:
    return cfg.start.finetune if cfg.start and cfg.start.finetune else FinetunePart()


def start_policy(bench: Bench) -> PushPolicy:
    """The greedy imitation start a fine-tuning arm began from (as it was, for the table)."""
    model = _rl_model("dagger", bench, _option_vec_env(bench))
    model.actor.load_state_dict(bench.start["actor"])
    return actor_policy(actor_fn(model))


# ---------------------------------------------------------------------------- RL arms
def _option_vec_env(bench: Bench) -> DummyVecEnv:
    """HER computes rewards through an env: the option env's `compute_reward` (Eqs. 8–10 or
    the chain box, on unscaled goals)."""
    opt = OptionEnv(bench.env, push_cap=bench.cfg.low.push_cap, grasp_cap=bench.cfg.low.grasp_cap)
    return DummyVecEnv([lambda: opt])


def _rl_model(arm: str, bench: Bench, vec_env: DummyVecEnv):
    cfg = bench.cfg
    if arm == "tqc":
        try:
            from vgpa_cli.rl.tqc import build_tqc
        except ImportError:
            raise VgpaError("the `tqc` arm needs sb3-contrib (pip install -e '.[contrib]')") \
                from None
        return build_tqc(cfg, vec_env)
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
    if arm not in ARMS or arm in (*FINE_TUNE, "dagger"):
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

    def validate() -> dict[str, float]:
        jobs = [(arm, s, bench.swallow_curve) for s in bench.val]
        return bench.summarise(twin_map(synced(), (bench, model), _greedy_job, jobs),
                               bench.swallow_curve) if twin is not None else \
            bench.validate(_greedy(arm, model), swallow=bench.swallow_curve)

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
            val = validate()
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
        labels = _run_dagger(model, bench, time.perf_counter() + DAGGER_SECONDS * budget)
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
def _dagger(bench: Bench, deadline: float | None, iterations: int | None = None):
    model = _rl_model("dagger", bench, _option_vec_env(bench))
    bench.labels = _run_dagger(model, bench, deadline, iterations)
    return model


def _run_dagger(model, bench: Bench, deadline: float | None,
                iterations: int | None = None) -> LabelSet:
    """DAgger on the bench until `deadline` (wall time) or for `iterations` of the run's
    `dagger_trials` trials each (the pipeline's budget, the trials in workers)."""
    teacher = make_teacher(bench.cfg, bench.world)
    per_iteration = DAGGER_TRIALS if iterations is None else _imitation(bench.cfg).trials
    rollout = push_rollout(bench.env, bench.world, bench.scenes, per_iteration, bench.rng,
                           deadline=deadline, teacher=teacher, workers=bench.workers)

    def counted(learner, beta, labels) -> int:
        n = rollout(learner, beta, labels)
        bench.trials += per_iteration
        bench.push_steps += n
        return n

    return dagger(model, counted, epochs=DAGGER_EPOCHS, batch_size=bench.cfg.low.batch_size,
                  rng=bench.rng, deadline=deadline, iterations=iterations,
                  final_epochs=DAGGER_FINAL_EPOCHS,
                  validate=lambda policy: bench.validate(policy, swallow=True)["harvest"],
                  log=lambda **row: bench.note(**row, **(
                      {"teacher_rollouts": teacher.rollouts} if teacher else {})))


def finetune_push(agent, labels: LabelSet, log: Callable[..., None] | None = None) -> None:
    """`push_finetune`: the push bench's fine-tuning arm on the run's own training scenes,
    validation scenes and env, for `finetune_trials` trials from the DAgger push (its actor
    and its expert's transitions); the RL actor replaces the DAgger actor (IBRL's critic
    choice is for training: the actor alone is what acts, measured on the bench)."""
    cfg = agent.cfg
    model = agent.low[R.PUSH]
    bench = Bench(cfg, agent.env.base.cfg, agent.train_scenes, agent.val_scenes,
                  agent.env.base, np.random.default_rng(cfg.seed + 11),
                  log=lambda line: log(line=line.strip()) if log else None,
                  start={"actor": copy.deepcopy(model.actor.state_dict()),
                         "labels": labels.arrays()})
    tuned = fine_tune_push(cfg.start.finetune.arm, bench, cfg.start.finetune.trials)
    model.actor.load_state_dict(tuned.actor.state_dict())
    model.actor_target.load_state_dict(tuned.actor.state_dict())
    agent.env.trial_over = True
