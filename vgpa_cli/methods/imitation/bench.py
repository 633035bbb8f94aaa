"""The push bench's setting: what every way of learning π_push alone trains and is measured in.

`Bench` holds the run's config and world, the training scenes (never the test split:
`training.build.pick_scenarios`), the validation scenes every choice of an arm is made on
(PAES's S, DAgger's kept iteration), one harvest env, and the counters and curve of the
arm training in it (`history`: `note` adds a row). `validate` runs greedy pushes on the
validation scenes in trial workers; `summarise` turns trial records into the figures,
wherever they ran (`methods.imitation.reward_arms` runs them in its twin).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th

from vgpa_cli.config import WorldConfig
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.methods.imitation.bc import LabelSet
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.teachers.bench_trial import PushPolicy, push_trial
from vgpa_cli.training.build import make_harvest_env, pick_scenarios, validation_scenarios
from vgpa_cli.training.config import FinetunePart, ImitationPart, TrainConfig
from vgpa_cli.training.contract import validation_seed

ANCHOR = 2.5
"""Every fine-tuning arm's actor is anchored to its start (TD3+BC's λ = 2.5): unanchored,
IBRL's and RLPD's greedy pushes collapsed within 25 trials of the actor's first update
(docs/decisions/teacher.md)."""
VALIDATE_EVERY = 25
"""Training trials between two greedy validations (PAES's S; DAgger's model selection)."""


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
    trials_of: Callable[[bool], list] | None = None
    """Runs the greedy validation trials of the arm now training (`swallow` → records), in
    its twin: set by `reward_arms` while an arm trains, None otherwise."""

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
        reached the sub-goal in the true world, and with `swallow` the harvest — in trial
        workers, or where `trials` says (an arm's twin: `reward_arms`)."""
        if self.trials_of is not None:
            return self.summarise(self.trials_of(swallow), swallow)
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


def imitation_part(cfg: TrainConfig) -> ImitationPart:
    """The config's DAgger settings (a bench config of a method without them: the defaults)."""
    return cfg.start.imitation if cfg.start and cfg.start.imitation else ImitationPart()


def finetune_part(cfg: TrainConfig) -> FinetunePart:
    """The config's fine-tuning settings (the defaults where it has none)."""
    return cfg.start.finetune if cfg.start and cfg.start.finetune else FinetunePart()
