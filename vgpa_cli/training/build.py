"""Building the pieces a run trains from its `TrainConfig` and its `WorldConfig`: the
training scenes (never of the held-out split), the harvest env every method trains in, and
VGPA's agent — the option env, the low level (SB3 DDPG + HER with PAES) and the high level
(DIOL) — with the parts of it a checkpoint saves."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from vgpa_cli.agents import sb3_adapter
from vgpa_cli.agents.controller import HierarchicalController
from vgpa_cli.agents.diol import DIOL
from vgpa_cli.agents.low_level import (
    GOAL_SCALE, HIGH_OBS_DIM, FailureAwareHerBuffer, OptionEnv,
)
from vgpa_cli.agents.paes import PaesDDPG, PaesSchedule, paes_schedule
from vgpa_cli.config import WorldConfig
from vgpa_cli.envs import observers
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import OBS_LAYOUT, StrawberryHarvestEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS, Scenario
from vgpa_cli.suites import check_training_suite
from vgpa_cli.training.config import TrainConfig


@dataclass
class Agent:
    cfg: TrainConfig
    env: OptionEnv
    vec_env: DummyVecEnv
    low: PaesDDPG
    high: DIOL
    train_scenes: list[Scenario]
    val_scenes: list[Scenario]

    @property
    def observer_name(self) -> str:
        """The observer training actually uses (`noisy` falls back to `state` without a
        fitted noise model)."""
        return getattr(self.env.base.observer, "name", "?")

    def controller(self) -> HierarchicalController:
        return controller_from(self.high, self.low, self.env.caps)

    @property
    def env_rng(self):
        """The harvest env's `np_random` (a checkpoint saves and restores it)."""
        return self.env.base.np_random

    def save_parts(self, folder: Path) -> None:
        """What a checkpoint holds of VGPA: the low level with its HER buffer, DIOL with
        its buffer."""
        sb3_adapter.save_model(self.low, folder)
        self.high.save(folder)

    def load_parts(self, folder: Path) -> None:
        self.low = sb3_adapter.load_model(PaesDDPG, folder, self.vec_env)  # type: ignore[assignment]
        self.high.load(folder)


def controller_from(high: DIOL, low: PaesDDPG, caps: dict[int, int]) -> HierarchicalController:
    return HierarchicalController(high=high, actor=low.actor_action, caps=dict(caps))


def make_training_observer(name: str):
    """`noisy` (the perception-calibrated noise model) when this build has one fitted, else
    ground truth (with a warning: the run then trains on exact state); `state` is ground
    truth."""
    factory = getattr(observers, "make_observer", None)
    if factory is None or name == "state":
        return observers.GroundTruth()
    try:
        return factory(name)
    except VgpaError as e:
        warnings.warn(f"observer '{name}' unavailable ({e}); training on ground truth",
                      stacklevel=2)
        return observers.GroundTruth()


def pick_scenarios(folder: str | Path, n: int) -> list[Scenario]:
    """The first `n` scenarios of `folder`, interleaved over the levels (slight, moderate,
    dense, slight, …) so a small `n` still covers every level. A folder holding any scenario
    of the held-out test split is refused: training never sees the test suite."""
    suite = load_suite(Path(folder))
    if not suite:
        raise VgpaError(f"no scenarios in {folder}")
    check_training_suite(suite, folder)
    by_level = {lvl: [s for s in suite if s.level == lvl] for lvl in LEVELS}
    mixed: list[Scenario] = []
    for k in range(max(len(v) for v in by_level.values())):
        mixed += [by_level[lvl][k] for lvl in LEVELS if k < len(by_level[lvl])]
    return mixed[:n]


def initial_schedule(cfg: TrainConfig) -> PaesSchedule:
    return paes_schedule([0.0, 0.0], c_alpha=cfg.c_alpha, c_sigma=cfg.c_sigma, c_g=cfg.c_g,
                         gamma_min=cfg.gamma_min, gamma_max=cfg.gamma_max, mastery=cfg.mastery)


def make_harvest_env(cfg: TrainConfig, scenes: list[Scenario], world: WorldConfig | None,
                     observer=None) -> StrawberryHarvestEnv:
    """The harvest env a run trains in: its scenes, its world, its training observer and
    its trial length."""
    return StrawberryHarvestEnv(scenarios=scenes, world_config=world or WorldConfig(),
                                observer=observer or make_training_observer(cfg.observer),
                                max_steps=cfg.max_steps)


def make_option_env(cfg: TrainConfig, scenes: list[Scenario], observer=None,
                    world: WorldConfig | None = None) -> OptionEnv:
    return OptionEnv(make_harvest_env(cfg, scenes, world, observer), push_cap=cfg.push_cap,
                     grasp_cap=cfg.grasp_cap)


def build_low(cfg: TrainConfig, vec_env: DummyVecEnv) -> PaesDDPG:
    task = vec_env.envs[0].base.cfg.task
    policy: Any = "MultiInputPolicy"
    if cfg.low_actor == "per_option":
        from vgpa_cli.agents.gated_policy import OptionGatedPolicy

        policy = OptionGatedPolicy
    model = PaesDDPG(
        policy, vec_env,
        learning_rate=cfg.low_lr, buffer_size=cfg.low_buffer_size,
        learning_starts=cfg.learning_starts, batch_size=cfg.low_batch_size, tau=cfg.low_tau,
        gamma=cfg.low_gamma, train_freq=1, gradient_steps=1,
        replay_buffer_class=FailureAwareHerBuffer if cfg.failure_absorbing else HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=cfg.n_sampled_goal,
                                  goal_selection_strategy="future",
                                  **({"failure_value": cfg.failure_value or
                                      -1.0 / (1.0 - cfg.low_gamma)}
                                     if cfg.failure_absorbing else {})),
        policy_kwargs=dict(net_arch=list(cfg.low_net)), seed=cfg.seed, verbose=0,
        device="cpu",
        stage_goals=[R.desired_goal(R.PUSH, task) * GOAL_SCALE,
                     R.desired_goal(R.GRASP, task) * GOAL_SCALE],
        option_slice=OBS_LAYOUT["option"], paes=cfg.paes, schedule=initial_schedule(cfg),
        kappa=cfg.kappa, plain_sigma=cfg.plain_sigma, explore_seed=cfg.seed + 1,
    )
    return sb3_adapter.silence(model)  # type: ignore[return-value]


def build_high(cfg: TrainConfig) -> DIOL:
    return DIOL(HIGH_OBS_DIM, hidden=tuple(cfg.high_net), lr=cfg.high_lr, gamma=cfg.high_gamma,
                tau=cfg.high_tau, batch_size=cfg.high_batch_size,
                buffer_size=cfg.high_buffer_size, seed=cfg.seed + 2)


def build_agent(cfg: TrainConfig, world: WorldConfig | None = None) -> Agent:
    """VGPA's agent for a run of `cfg` in `world` (default: the default world)."""
    th.set_num_threads(cfg.torch_threads)
    scenes = pick_scenarios(cfg.scenarios, cfg.n_scenarios)
    env = make_option_env(cfg, scenes, world=world)
    env.reset(seed=cfg.seed)
    vec_env = DummyVecEnv([lambda: env])
    low = build_low(cfg, vec_env)
    high = build_high(cfg)
    val = scenes[: cfg.validation_scenes]
    return Agent(cfg, env, vec_env, low, high, scenes, val)
