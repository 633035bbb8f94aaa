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
from typing import Any

import numpy as np

from vgpa_cli.envs import rewards as R
from vgpa_cli.errors import VgpaError
from vgpa_cli.methods.imitation.bc import LabelSet, actor_fn
from vgpa_cli.methods.imitation.bench import Bench, finetune_part, imitation_part
from vgpa_cli.methods.imitation.dagger import run_bench_dagger
from vgpa_cli.methods.imitation.reward_arms import (
    FINE_TUNE, _greedy, _option_vec_env, _rl, _rl_model, fine_tune_push,
)
from vgpa_cli.teachers.bench_trial import PushPolicy, actor_policy

ARMS = ("ddpg", "ddpg-nopaes", "td3", "sac-rlpd", "bc-ddpg", "dagger", "dagger-ddpg", "tqc",
        "tqc-zoo", "tqc-ddpg", *FINE_TUNE)

PIPELINE_BUDGET = ("dagger", *FINE_TUNE)
"""The arms that can train on the pipeline's own budget (`train_arm` with no `seconds`):
DAgger's `start.imitation.iterations` × `start.imitation.trials`, a fine-tuning's `start.finetune.trials`."""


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
        model = _dagger(bench, None, iterations=imitation_part(bench.cfg).iterations)
    elif seconds is None:
        model = fine_tune_push(arm, bench, finetune_part(bench.cfg).trials)
    else:
        deadline = t0 + seconds
        model = (_dagger if arm == "dagger" else lambda b, d: _rl(arm, b, d))(bench, deadline)
    return _greedy(arm, model), model, {
        "arm": arm, "train_s": time.perf_counter() - t0, "trials": bench.trials,
        "push_steps": bench.push_steps, "history": bench.history,
        **({"ibrl_il_share": model.il_share[0] / max(1, model.il_share[1])}
           if arm in FINE_TUNE and FINE_TUNE[arm].get("ibrl") else {})}


def start_policy(bench: Bench) -> PushPolicy:
    """The greedy imitation start a fine-tuning arm began from (as it was, for the table)."""
    model = _rl_model("dagger", bench, _option_vec_env(bench))
    model.actor.load_state_dict(bench.start["actor"])
    return actor_policy(actor_fn(model))




def _dagger(bench: Bench, deadline: float | None, iterations: int | None = None):
    model = _rl_model("dagger", bench, _option_vec_env(bench))
    bench.labels = run_bench_dagger(model, bench, deadline, iterations)
    return model


def finetune_push(agent, labels: LabelSet, log: Callable[..., None] | None = None) -> None:
    """`start.finetune`: the push bench's fine-tuning arm on the run's own training scenes,
    validation scenes and env, for `start.finetune.trials` trials from the DAgger push (its actor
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
