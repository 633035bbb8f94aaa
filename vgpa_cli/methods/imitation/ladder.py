"""The ladder's learners (issue 32): π_push learnt by reward alone on one rung, at an env-step
budget, with the diagnostics of why it did or did not learn.

Every learner is a reward-only RL arm of the push bench (`reward_arms`): `ddpg` (the paper's
DDPG + HER + PAES), `ddpg-nopaes` (the same, a fixed Gaussian instead of PAES), `td3`
(DDPG's nets, γ and PAES with TD3's critic: the one change that isolates a pessimistic
critic, `rl.td3`), `tqc` (sb3-contrib's TQC + HER at the bench's first settings), `tqc-zoo`
(at rl-zoo3's FetchPush settings), `tqc-ddpg` (at DDPG's nets and γ), and `sac-rlpd` (SAC +
HER with RLPD's critics, `rl.rlpd`). Each trains on the rung's training scenes until its training
trials have taken `max_steps` push steps (the last trial cut there), validating greedily on
12 of the rung's val scenes every `Bench.validate_every` trials and at the end: the success
curve against env steps is `Bench.history`.

Counted and asserted for every training: no demonstration (no expert transition in any
buffer, no label) and no scripted action (PAES's guide is off on the bench: no action of
the behaviour policy came from anything but the learner's own networks). The diagnostics'
tuned push (`evaluation.ladder_diagnostics.reachability`) acts after the training, in
probe trials whose steps nobody stores.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation import ladder_diagnostics as D
from vgpa_cli.methods.imitation.bench import Bench
from vgpa_cli.methods.imitation.reward_arms import rl_push
from vgpa_cli.rl.paes import GUIDE
from vgpa_cli.policy.observation import scale_obs
from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.teachers.bench_trial import PushPolicy
from vgpa_cli.training.contract import validation_seed

LEARNERS = ("ddpg", "ddpg-nopaes", "td3", "tqc", "tqc-zoo", "tqc-ddpg", "sac-rlpd")
PROBE_TRIALS = 6
"""Exploring trials after training from whose push states the tuned push is tried."""
CRITIC_SCENES = 12
"""Val scenes (trial 0) whose greedy rollouts the critic is checked on."""


def counted_help(model, bench: Bench) -> dict[str, int]:
    """What of the training was not the learner's own: expert transitions or labels
    (`demonstrations`) and behaviour actions from a guide or script (`scripted_actions`)."""
    demos = getattr(model, "demos", None)
    n_demos = 0 if demos is None else (len(demos) if hasattr(demos, "__len__") else 1)
    labels = 0 if bench.labels is None else len(bench.labels)
    guided = int(getattr(model, "mode_counts", {}).get(GUIDE, 0))
    guide = getattr(model, "guide_actor", None) is not None
    return {"demonstrations": n_demos + labels, "scripted_actions": guided + int(guide)}


def train_on_rung(learner: str, bench: Bench, max_steps: int,
                  probe_trials: int = PROBE_TRIALS, critic_scenes: int = CRITIC_SCENES
                  ) -> tuple[PushPolicy, Any, dict[str, Any]]:
    """Train `learner` on the bench's scenes for `max_steps` push steps: its greedy policy,
    its model, and the result (budget, curve, counts, diagnostics)."""
    if learner not in LEARNERS:
        raise VgpaError(f"unknown ladder learner '{learner}' ({', '.join(LEARNERS)})")
    t0 = time.perf_counter()
    validating = [0.0]
    validate = bench.validate

    def timed(*args: Any, **kw: Any) -> dict[str, float]:
        t = time.perf_counter()
        try:
            return validate(*args, **kw)
        finally:
            validating[0] += time.perf_counter() - t

    bench.validate = timed  # type: ignore[method-assign]
    policy, model = rl_push(learner, bench, max_steps)
    if not bench.history or bench.history[-1]["push_steps"] != bench.push_steps:
        val = bench.validate(policy, swallow=bench.swallow_curve)
        bench.note(reached=val["reached"], in_set=val["in_set"],
                   **({"harvest": val["harvest"]} if "harvest" in val else {}))
    train_s = time.perf_counter() - t0
    bench.validate = validate  # type: ignore[method-assign]
    help_ = counted_help(model, bench)
    if help_["demonstrations"] or help_["scripted_actions"]:
        raise AssertionError(f"{learner} trained with help: {help_}")
    if bench.push_steps > max_steps:
        raise AssertionError(f"{learner} took {bench.push_steps} env steps of {max_steps}")
    t1 = time.perf_counter()
    diagnostics = {"contact_share": bench.touched / bench.trials if bench.trials else None,
                   **D.her_positive(model.replay_buffer),
                   **D.critic_error(bench.env, [(s, validation_seed(s))
                                                for s in bench.val[:critic_scenes]],
                                    policy, lambda o, a: D.critic_value(model, o, a),
                                    float(model.gamma)),
                   **_reachability(model, bench, probe_trials)}
    return policy, model, {
        "learner": learner, "env_steps": bench.push_steps, "budget_steps": max_steps,
        "trials": bench.trials, "train_s": train_s, "validate_s": validating[0],
        "diagnostics_s": time.perf_counter() - t1,
        "s_per_1000_steps": 1000.0 * (train_s - validating[0]) / max(1, bench.push_steps),
        "updates": int(getattr(model, "_n_updates", 0)),
        "update_ratio": float(getattr(model, "update_ratio", bench.cfg.low.update_ratio)),
        "curve": [dict(r) for r in bench.history], **help_, "diagnostics": diagnostics}


def _reachability(model, bench: Bench, trials: int) -> dict[str, Any]:
    """`ladder_diagnostics.reachability` from the learner's own behaviour policy after the
    training (its exploration generators and counts put back after)."""
    paes = hasattr(model, "mode_counts")
    kept = (getattr(model, "explore_rng", None), dict(getattr(model, "mode_counts", {})))
    if paes:
        model.explore_rng = np.random.default_rng(bench.cfg.seed + 3200)
    starts = bench.cfg.low.learning_starts

    def behave(obs):
        return sb3.behaviour_action(model, scale_obs(obs), starts)[0]

    jobs = [(bench.scene(), bench.seed()) for _ in range(trials)]
    try:
        return D.reachability(bench.env, jobs, behave, bench.world,
                              np.random.default_rng(bench.cfg.seed + 3201))
    finally:
        if paes:
            model.explore_rng = kept[0]
            model.mode_counts.clear()
            model.mode_counts.update(kept[1])
