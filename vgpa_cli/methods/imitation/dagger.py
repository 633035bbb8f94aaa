"""DAgger for the low level (Ross et al. 2011): the loop, the push's and the grasp's rollouts,
and `vgpa-dagger`'s start of Algorithm 1 (docs/design.md §5 "Demonstrations start a learner").

`dagger` is the loop: in iteration i the option is rolled out with the expert acting with
probability β_i = 0.5^i and the learner otherwise; the expert labels *every* state the
option visits; the labels are aggregated and the learner's actor refitted by behaviour
cloning (`methods.imitation.bc.bc_fit`). A fixed number of iterations (the pipeline: the same seed
gives the same policies) or a wall-clock deadline (the push bench).

The rollouts run bench trials (`evaluation.push_bench.push_trial`, the vision-guided
schedule) on training scenes only:

- the push's: pushes by the mixture, labelled by the reactive scripted push
  (`teachers.experts.PushExpert`), or by the privileged teacher's choice of push for each
  trial (`start.imitation.teacher = "privileged"`, `teachers.privileged`); no grasp;
- the grasp's: pushes by the greedy learnt π_push (the states the grasp will really be handed),
  the grasp by the mixture, labelled by the reactive scripted swallow
  (`teachers.experts.SwallowExpert`) — its after-push curriculum, and from the scenario's start
  where nothing is in the way.

`initialise_low_level` is what `train_vgpa` calls before epoch 1 for a run with
`imitation = "dagger"`: the push first, then the grasp after it; the labels are kept in the
run's folder (`dagger_push.npz`, `dagger_grasp.npz`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.envs import rewards as R
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.methods.imitation.bench import imitation_part
from vgpa_cli.methods.imitation.bc import (
    LabelSet,
    actor_fn,
    bc_fit,
    beta_schedule,
    pretrain_critic,
)
from vgpa_cli.policy.observation import scale_obs
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.teachers.bench_trial import (
    PUSH_CAP,
    PushPolicy,
    PushStep,
    actor_policy,
    push_trial,
)
from vgpa_cli.teachers.experts import SwallowExpert
from vgpa_cli.teachers.privileged import PrivilegedTeacher, expert_for_trial

FIRST_ROUNDS = 20
"""A first iteration whose trials labelled nothing (none began the option: a few trials
on scenes with nothing in the grasp's way, or pushes that took a short trial's every step)
rolls out again, up to this many rounds, before DAgger gives up; an iteration that labels
at all rolls once, so a run that labelled in its first round is unchanged by it."""

Rollout = Callable[[PushPolicy | None, float, LabelSet], int]
"""Roll trials out with the learner (None: the expert only) mixed at β, labelling into the
set; returns the labelled steps."""


def dagger(model, rollout: Rollout, *, epochs: int, batch_size: int,
           rng: np.random.Generator, iterations: int | None = None,
           deadline: float | None = None, final_epochs: int = 0,
           validate: Callable[[PushPolicy], float] | None = None,
           log: Callable[..., None] | None = None) -> LabelSet:
    """The DAgger loop on `model`'s actor (module doc). With `validate`, the iteration whose
    policy scores best is kept (ties: the later one); `final_epochs` refits once more on
    all labels at the end. Returns the aggregated labels."""
    labels = LabelSet()
    best: tuple[float, Any] = (-1.0, None)
    i = 0
    while (iterations is None or i < iterations) and (
            deadline is None or time.perf_counter() < deadline):
        learner = None if i == 0 else actor_policy(actor_fn(model))
        beta = beta_schedule(i)
        rollout(learner, beta, labels)
        for _ in range(FIRST_ROUNDS - 1):  # the first labels: roll on while none came
            if len(labels):
                break
            rollout(learner, beta, labels)
        if not len(labels):  # nothing to fit: a clear error, not numpy's on an empty stack
            raise VgpaError(f"DAgger's first rollouts labelled no step in {FIRST_ROUNDS} "
                            "rounds: every trial ended before the option began (a max_steps "
                            "too short for the pushes before a grasp?); give the trials "
                            "more steps or more trials")
        loss = bc_fit(model, labels, epochs=epochs, batch_size=batch_size, rng=rng)
        row: dict[str, Any] = {"iteration": i, "beta": beta, "labels": len(labels),
                               "bc_loss": loss}
        if validate is not None:
            score = validate(actor_policy(actor_fn(model)))
            row["val"] = score
            if score >= best[0]:
                best = (score, copy.deepcopy(model.actor.state_dict()))
        if log is not None:
            log(**row)
        i += 1
    if final_epochs:
        loss = bc_fit(model, labels, epochs=final_epochs, batch_size=batch_size, rng=rng,
                      cosine=True)
        if log is not None:
            log(iteration="final", labels=len(labels), bc_loss=loss)
    elif best[1] is not None:
        model.actor.load_state_dict(best[1])
    return labels


def _mixture(expert: Callable[[np.ndarray], np.ndarray], learner: PushPolicy | None,
             beta: float, rng: np.random.Generator) -> PushPolicy:
    def act(obs):
        if learner is None or rng.random() < beta:
            return expert(obs["observation"])
        return learner(obs)
    return act


def _label(labels: LabelSet, scenario: Scenario, expert) -> Callable[[PushStep], None]:
    def record(ps: PushStep) -> None:
        labels.add(scenario, scale_obs(ps.obs), expert(ps.obs["observation"]), ps.action,
                   scale_obs(ps.next_obs), ps.reward, bool(ps.info["harvest_success"]))
    return record


MIXTURE_STREAM = 0x4D49
"""A DAgger trial's β-mixture draws come from its own generator, keyed by the trial's seed
and this stream: the trial is the same wherever it runs (`evaluation.parallel`)."""


def draw_trials(rng: np.random.Generator, scenes: list[Scenario], n: int,
                dense_weight: float = 1.0) -> list[tuple[Scenario, int]]:
    """`n` (scene, reset seed) pairs drawn from the run's generator before any is rolled out,
    so a batch of trials is fixed before workers take it; a dense scene `dense_weight` times
    as likely as another (1: uniform, drawn as it always was)."""
    if dense_weight == 1.0:
        return [(scenes[int(rng.integers(len(scenes)))], int(rng.integers(2**31 - 1)))
                for _ in range(n)]
    p = np.array([dense_weight if s.level == "dense" else 1.0 for s in scenes])
    p /= p.sum()
    return [(scenes[int(rng.choice(len(scenes), p=p))], int(rng.integers(2**31 - 1)))
            for _ in range(n)]


def mixture_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, MIXTURE_STREAM])


def push_rollout(env, world, scenes: list[Scenario], trials: int,
                 rng: np.random.Generator, deadline: float | None = None,
                 cap: int = PUSH_CAP, teacher: PrivilegedTeacher | None = None,
                 workers: int | None = None, dense_weight: float = 1.0) -> Rollout:
    """The push's DAgger rollouts: `trials` trials on random training scenes, each push
    ended after `cap` steps (a run's own `push_cap`), labelled by the reactive tuned push or,
    with `teacher`, by the member of the push family the privileged teacher chose for that
    trial (`teachers.privileged`). The trials run in `workers` (`evaluation.parallel`; a
    `deadline` runs them here, one by one, until it passes)."""
    expert_of = expert_for_trial(teacher, world)

    def one(job: tuple[Scenario, int]) -> tuple[LabelSet, int]:
        s, seed = job
        labels, before = LabelSet(), teacher.rollouts if teacher else 0
        expert = expert_of(env, s, seed)
        push_trial(env, s, seed, _mixture(expert, learner_now[0], beta_now[0],
                                          mixture_rng(seed)),
                   swallow=False, on_push_step=_label(labels, s, expert), cap=cap)
        searched = 0
        if teacher is not None:  # the caller counts it, wherever the trial ran
            searched, teacher.rollouts = teacher.rollouts - before, before
        return labels, searched

    learner_now: list[PushPolicy | None] = [None]
    beta_now = [1.0]

    def rollout(learner, beta, labels) -> int:
        n0 = len(labels)
        learner_now[0], beta_now[0] = learner, beta
        jobs = draw_trials(rng, scenes, trials, dense_weight)
        if deadline is not None:  # a wall-clock budget: trial by trial, here
            results = (one(j) for j in jobs if time.perf_counter() <= deadline)
        else:
            results = trial_map(one, jobs, workers)
        for part, searched in results:
            labels.extend(part)
            if teacher is not None:
                teacher.rollouts += searched
        return len(labels) - n0
    return rollout


def make_teacher(cfg, world) -> PrivilegedTeacher | None:
    """The run's DAgger push teacher (`start.imitation.teacher`): None for the reactive tuned
    push (`scripted`)."""
    im = cfg.start.imitation if cfg.start is not None else None
    return PrivilegedTeacher(world) if im is not None and im.teacher == "privileged" else None


def grasp_rollout(env, world, scenes: list[Scenario], trials: int, push: PushPolicy,
                  rng: np.random.Generator, cap: int = PUSH_CAP,
                  workers: int | None = None, dense_weight: float = 1.0) -> Rollout:
    """The grasp's DAgger rollouts: the learnt push (each push ended after `cap` steps)
    hands over, the mixture grasps; the trials in `workers`."""
    expert = SwallowExpert(world)

    def rollout(learner, beta, labels) -> int:
        n0 = len(labels)

        def one(job: tuple[Scenario, int]) -> LabelSet:
            s, seed = job
            part = LabelSet()
            push_trial(env, s, seed, push,
                       grasp=_mixture(expert, learner, beta, mixture_rng(seed)),
                       on_grasp_step=_label(part, s, expert), cap=cap)
            return part

        for part in trial_map(one, draw_trials(rng, scenes, trials, dense_weight), workers):
            labels.extend(part)
        return len(labels) - n0
    return rollout


PushTuner = Callable[[Any, LabelSet, Callable[..., None] | None], None]
"""Fine-tunes the agent's DAgger push from its labels (`push_arms.finetune_push`)."""


def initialise_low_level(agent, run_dir: Path, log: Callable[..., None] | None = None,
                         tune_push: PushTuner | None = None) -> None:
    """`imitation = "dagger"`: π_push, then π_grasp after it, learnt by DAgger on the run's
    training scenes in its world through its training observer (module doc)."""
    cfg = agent.cfg
    im = cfg.start.imitation
    env = agent.env.base
    world = env.cfg
    rng = np.random.default_rng(cfg.seed + 7)
    scenes = agent.train_scenes
    push_model, grasp_model = agent.low[R.PUSH], agent.low[R.GRASP]

    def note(option):
        return (lambda **row: log(option=option, **row)) if log else None

    labels = {R.PUSH: dagger(
        push_model, push_rollout(env, world, scenes, im.trials, rng, cap=cfg.low.push_cap,
                                 teacher=make_teacher(cfg, world),
                                 dense_weight=im.dense_weight),
        epochs=im.epochs, batch_size=cfg.low.batch_size, rng=rng,
        iterations=im.iterations, final_epochs=im.final_epochs,
        log=note("push"))}
    _save(labels[R.PUSH], Path(run_dir) / "dagger_push.npz")
    if cfg.start.finetune is not None and tune_push is not None:  # reward fine-tuning, anchored to it
        tune_push(agent, labels[R.PUSH], note("push-finetune"))
    push = actor_policy(actor_fn(push_model))
    labels[R.GRASP] = dagger(
        grasp_model, grasp_rollout(env, world, scenes, im.trials, push, rng,
                                   cap=cfg.low.push_cap, dense_weight=im.dense_weight),
        epochs=im.epochs, batch_size=cfg.low.batch_size, rng=rng,
        iterations=max(1, im.iterations // 2),
        final_epochs=im.final_epochs, log=note("grasp"))
    _save(labels[R.GRASP], Path(run_dir) / "dagger_grasp.npz")
    if cfg.low.learns:  # fine-tuning follows: critics that rate the cloned behaviour
        for j, option_labels in labels.items():
            demos = LabelSet.from_arrays(expert_transitions(option_labels.arrays()))
            pretrain_critic(agent.low[j], demos, steps=cfg.start.critic_pretrain_steps,
                            batch_size=cfg.low.batch_size)
    agent.env.trial_over = True  # the option env starts a fresh trial next


def expert_transitions(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Of labelled steps (`LabelSet.arrays()`), those the expert itself took: its own
    transitions (DAgger's learner steps label states; they are no transitions of the
    expert)."""
    own = np.all(np.isclose(data["taken"], data["actions"]), axis=1)
    return {k: v[own] for k, v in data.items()}


def load_labels(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def demo_buffer(data: dict[str, np.ndarray]):
    """A `DemoBuffer` of expert transitions (`expert_transitions`' arrays)."""
    from vgpa_cli.methods.imitation.demo import DemoBuffer

    keys = ("observation", "achieved_goal", "desired_goal")
    return DemoBuffer(obs={k: data[f"obs.{k}"] for k in keys},
                      next_obs={k: data[f"next_obs.{k}"] for k in keys},
                      actions=data["taken"], rewards=data["rewards"])


def attach_imitation_demos(agent, run_dir: Path) -> None:
    """An imitation-started run that goes on training its low level: each option's model
    draws on the expert's own transitions of its DAgger phase (DDPGfD, `methods.imitation.demo`), read
    from the run's folder (so a resumed run has them again)."""
    for j, name in ((R.PUSH, "push"), (R.GRASP, "grasp")):
        model = agent.low[j]
        model.demos = demo_buffer(expert_transitions(
            load_labels(Path(run_dir) / f"dagger_{name}.npz")))
        model.demo_rng = np.random.default_rng(agent.cfg.seed + 100 + j)


def _save(labels: LabelSet, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **labels.arrays())
    tmp.replace(path)


# ---------------------------------------------------------------------------- the bench's driver
DAGGER_TRIALS = 60
"""Trials rolled out per DAgger iteration under a wall-clock budget (`--minutes`); the fits'
epochs are the config's `start.imitation.epochs` and `final_epochs`, as the pipeline's."""


def run_bench_dagger(model, bench, deadline: float | None,
                iterations: int | None = None) -> LabelSet:
    """DAgger on the push bench (`methods.imitation.bench.Bench`) until `deadline` (wall time) or for `iterations` of the run's
    `dagger_trials` trials each (the pipeline's budget, the trials in workers)."""
    teacher = make_teacher(bench.cfg, bench.world)
    im = imitation_part(bench.cfg)
    per_iteration = DAGGER_TRIALS if iterations is None else im.trials
    rollout = push_rollout(bench.env, bench.world, bench.scenes, per_iteration, bench.rng,
                           deadline=deadline, teacher=teacher, workers=bench.workers,
                           dense_weight=im.dense_weight)

    def counted(learner, beta, labels) -> int:
        n = rollout(learner, beta, labels)
        bench.trials += per_iteration
        bench.push_steps += n
        return n

    return dagger(model, counted, epochs=im.epochs, batch_size=bench.cfg.low.batch_size,
                  rng=bench.rng, deadline=deadline, iterations=iterations,
                  final_epochs=im.final_epochs,
                  validate=lambda policy: bench.validate(policy, swallow=True)["harvest"],
                  log=lambda **row: bench.note(**row, **(
                      {"teacher_rollouts": teacher.rollouts} if teacher else {})))
