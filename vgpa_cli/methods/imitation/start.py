"""How a demonstration method's low level starts: the `start` of `vgpa-demo`, `vgpa-dagger`,
`vgpa-ibrl` and `vgpa-dagger-ft` (`training.contract.LowLevelStart`; docs/design.md §5
"Demonstrations start a learner").

- `vgpa-demo`: the low level learns by DDPG + HER with a demonstration buffer in every batch
  and a Q-filtered BC loss (`methods.imitation.demo.DemoDDPG`), the demonstrations the
  oracle's and the scripted push's trials on the run's own training scenes;
- `vgpa-dagger` and its variants: before Algorithm 1, π_push and then π_grasp are learnt by
  DAgger from the run's teacher (`methods.imitation.dagger`), the push fine-tuned by reward
  first when the method says so (`methods.imitation.push_arms.finetune_push`); a low level
  that goes on training after it keeps the expert's own transitions (DDPGfD).

VGPA's loop calls this through the method record and never imports it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.methods.imitation.dagger import (
    attach_imitation_demos,
    initialise_low_level,
)
from vgpa_cli.methods.imitation.demo import DemoDDPG
from vgpa_cli.methods.imitation.push_arms import finetune_push
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.policy.observation import OBS_LAYOUT, scale_obs
from vgpa_cli.training.config import TrainConfig

DEMO_TRIALS = 3
"""Trials per training scene that `vgpa-demo` records demonstrations of (3: the certified
trial starts)."""
DEMO_CONTROLLERS = ("oracle", "scripted-push")


def learns_from_demos(cfg: TrainConfig) -> bool:
    """Whether the low level's updates draw on a demonstration buffer: `vgpa-demo`, and an
    imitation-started run whose low level Algorithm 1 goes on training (DDPGfD)."""
    s = cfg.start
    return s is not None and (s.demonstrations is not None
                              or (s.imitation is not None and cfg.low.learns))


class ImitationStart:
    """`LowLevelStart` of the demonstration methods (module doc)."""

    def model_class(self, cfg: TrainConfig) -> tuple[type, dict[str, Any]]:
        if learns_from_demos(cfg):
            return DemoDDPG, {"demo_batch": cfg.low.demo_batch}
        return PaesDDPG, {}

    def begin(self, agent, run_dir: Path, log: Callable[..., None] | None) -> None:
        if agent.cfg.start.imitation is not None:
            initialise_low_level(agent, run_dir, log=log, tune_push=finetune_push)

    def attach(self, agent, run_dir: Path) -> None:
        cfg = agent.cfg
        if cfg.start.imitation is not None and cfg.low.learns:  # the DAgger phase's own
            attach_imitation_demos(agent, run_dir)
        elif cfg.start.demonstrations is not None:
            attach_recorded_demos(agent, run_dir)


START = ImitationStart()


def attach_recorded_demos(agent, run_dir: Path) -> None:
    """`vgpa-demo`: each option's model gets its demonstration buffer — from the config's
    `start.demonstrations.file`, or recorded once into the run's folder from the oracle and the scripted push
    on the run's own training scenes (`DEMO_TRIALS` trials each, the protocol's trial starts;
    successful trials only are used)."""
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
    from vgpa_cli.evaluation.demos import record_demos, write_demos
    from vgpa_cli.methods.imitation.demo import load_demo_buffers
    from vgpa_cli.training.build import make_training_observer

    cfg = agent.cfg
    given = cfg.start.demonstrations.file
    path = Path(given) if given else Path(run_dir) / "demos.npz"
    if not given and not path.is_file():
        # whole trials (the world's own length), through the run's training observer
        env = StrawberryHarvestEnv(scenarios=agent.train_scenes, world_config=agent.env.base.cfg,
                                   observer=make_training_observer(cfg.run.observer))
        try:
            arrays = record_demos(agent.train_scenes, list(DEMO_CONTROLLERS), DEMO_TRIALS, env)
        finally:
            env.close()
        write_demos(arrays, path, {"suite": cfg.run.scenarios, "perception": cfg.run.observer,
                                   "trials": DEMO_TRIALS, "controllers": list(DEMO_CONTROLLERS)})
    buffers = load_demo_buffers(path, tuple(agent.low), agent.env.base.compute_reward,
                                scale_obs, OBS_LAYOUT)
    for j, model in agent.low.items():
        model.demos = buffers[j]
        model.demo_rng = np.random.default_rng(cfg.seed + 100 + j)
