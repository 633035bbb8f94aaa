"""VGPA's agent for a run, from its `TrainConfig` and `WorldConfig`: the option env, one
low-level policy per option (π_push, π_grasp: each an SB3 DDPG with its own actor, critic,
target nets, HER buffer and PAES stage), the high level (DIOL), the start-state curriculum —
with the parts of it a checkpoint saves.

The low level's SB3 class is the run's start's (`training.contract.LowLevelStart`): PAES's
own DDPG by default, a demonstration method's subclass otherwise — so this module knows no
demonstration method."""

from __future__ import annotations

import copy
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th
from vgpa_cli.rl.her import HerBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from vgpa_cli.config import WorldConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.options import OptionEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.legacy import old_module_names
from vgpa_cli.methods.vgpa.curriculum import StartCurriculum
from vgpa_cli.methods.vgpa.diol import DIOL
from vgpa_cli.methods.vgpa.loaders import LOW_FOLDERS
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.rl.paes import PaesSchedule, as_stage, paes_schedule
from vgpa_cli.policy.controller import HierarchicalController
from vgpa_cli.policy.observation import GOAL_SCALE, HIGH_OBS_DIM, OBS_LAYOUT
from vgpa_cli.rl import sb3_adapter
from vgpa_cli.rl.asymmetric import AsymmetricPolicy
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.training.build import make_option_env, pick_scenarios, validation_scenarios
from vgpa_cli.training.config import TrainConfig
from vgpa_cli.training.contract import LowLevelStart
from vgpa_cli.training.methods import method

OPTIONS = (R.PUSH, R.GRASP)


@dataclass
class Agent:
    cfg: TrainConfig
    env: OptionEnv
    vec_env: DummyVecEnv
    low: dict[int, PaesDDPG]
    """π_push and π_grasp: one SB3 model per option, each trained on its own samples only."""
    high: DIOL
    train_scenes: list[Scenario]
    val_scenes: list[Scenario]
    schedule: PaesSchedule
    """PAES's α, σ, γ and S of both stages (Eqs. 5–6), shared by the two models."""
    curriculum: StartCurriculum
    best_actors: dict[int, th.nn.Module | None]
    """Each option's actor as it was when its smoothed success last peaked (PAES's `best`
    guide)."""
    val_source: str = ""
    """Where `val_scenes` come from (`validation_scenarios`)."""
    low_class: type[PaesDDPG] = PaesDDPG
    """The SB3 class of the low-level models (the run's start's; a resume loads the same)."""

    @property
    def observer_name(self) -> str:
        """The observer training actually uses (`noisy` falls back to `state` without a
        fitted noise model)."""
        return getattr(self.env.base.observer, "name", "?")

    def controller(self) -> HierarchicalController:
        return controller_from(self.high, self.low, self.env.caps, self.cfg.high.initiation_sets,
                               self.cfg.high.push_initiation)

    @property
    def env_rng(self):
        """The harvest env's `np_random` (a checkpoint saves and restores it)."""
        return self.env.base.np_random

    def set_schedule(self, schedule: PaesSchedule) -> None:
        """After an epoch: the new PAES schedule, the `best` snapshots of stages at a new
        peak, and each model's guide (`PaesSchedule.guide`; see `methods.vgpa.paes`)."""
        for j in OPTIONS:
            if schedule.success[j] >= self.schedule.best[j] and schedule.success[j] > 0:
                self.best_actors[j] = copy.deepcopy(self.low[j].actor)
        self.schedule = schedule
        for j, model in self.low.items():
            model.schedule = schedule
            model.guide_actor = self._guide(j, schedule.guide[j])

    def _guide(self, j: int, g: int | None):
        if g is None:
            return None
        if g == j:  # the stage's own best snapshot
            actor = self.best_actors[j]
            if actor is None:
                return None
            return lambda obs: _forward(actor, obs)
        other, goal = self.low[g], R.desired_goal(g, self.env.base.cfg.task) * GOAL_SCALE
        return lambda obs: other.actor_action(as_stage(obs, goal, OBS_LAYOUT["option"], g))

    # ------------------------------------------------------------------ the twin's copy
    def acting_state(self) -> dict:
        """What a forked copy of this agent needs to act as this one acts now (the loop's
        twin, `evaluation.parallel.Twin`): each low model's (`rl.sb3_adapter.acting_state`:
        weights only when they changed), the PAES schedule and the `best` snapshots, DIOL's
        nets."""
        sent = self.__dict__.setdefault("_sent_versions", {})
        return {"low": {j: sb3_adapter.acting_state(m, sent) for j, m in self.low.items()},
                "schedule": self.schedule,
                "best": {j: None if a is None else a.state_dict()
                         for j, a in self.best_actors.items()},
                "high": (self.high.q1.state_dict(), self.high.q2.state_dict())}

    def load_acting_state(self, state: dict) -> None:
        """`acting_state` of the agent this one is a copy of."""
        for j, m in self.low.items():
            sb3_adapter.load_acting_state(m, state["low"][j])
        for j, best in state["best"].items():
            if best is None:
                self.best_actors[j] = None
            else:
                if self.best_actors[j] is None:
                    self.best_actors[j] = copy.deepcopy(self.low[j].actor)
                self.best_actors[j].load_state_dict(best)
        self.schedule = state["schedule"]
        for j, m in self.low.items():
            m.schedule = self.schedule
            m.guide_actor = self._guide(j, self.schedule.guide[j])
        self.high.q1.load_state_dict(state["high"][0])
        self.high.q2.load_state_dict(state["high"][1])

    def save_parts(self, folder: Path) -> None:
        """What a checkpoint holds of VGPA: each option's model with its HER buffer, DIOL
        with its buffer, the `best` snapshots, the curriculum's pool."""
        for j, sub in LOW_FOLDERS.items():
            (folder / sub).mkdir(parents=True, exist_ok=True)
            sb3_adapter.save_model(self.low[j], folder / sub)
        self.high.save(folder)
        th.save({j: None if a is None else a.state_dict() for j, a in self.best_actors.items()},
                folder / "best_actors.pt")
        with open(folder / "curriculum.pkl", "wb") as f:
            pickle.dump(self.curriculum.state(), f)

    def take_low_level(self, run_dir: Path) -> None:
        """π_push's and π_grasp's actors from another run's last checkpoint
        (`start.from_run`): their weights only (not the critics, buffers or high level)."""
        from vgpa_cli.training.checkpoint import checkpoint_dir

        folder = checkpoint_dir(Path(run_dir))
        for j, sub in LOW_FOLDERS.items():
            path = folder / sub / sb3_adapter.MODEL_FILE
            if not path.is_file():
                raise VgpaError(f"start.from_run: {run_dir} has no checkpoint of its low "
                                f"level ({path} missing)")
            saved = sb3_adapter.load_actor(self.low_class, path).actor.state_dict()
            mine = self.low[j].actor.state_dict()
            if {k: v.shape for k, v in saved.items()} != {k: v.shape for k, v in mine.items()}:
                raise VgpaError(f"start.from_run: {run_dir}'s actors have another shape than "
                                f"this run's low_net {list(self.cfg.low.net)}")
            self.low[j].actor.load_state_dict(saved)
            self.low[j].actor_target.load_state_dict(saved)
        self.env.trial_over = True

    def load_parts(self, folder: Path) -> None:
        for j, sub in LOW_FOLDERS.items():
            self.low[j] = sb3_adapter.load_model(self.low_class, folder / sub,  # type: ignore[assignment]
                                                 self.vec_env)
        self.high.load(folder)
        saved = th.load(folder / "best_actors.pt", weights_only=False)
        for j, state in saved.items():
            self.best_actors[j] = None
            if state is not None:
                actor = copy.deepcopy(self.low[j].actor)
                actor.load_state_dict(state)
                self.best_actors[j] = actor
        with open(folder / "curriculum.pkl", "rb") as f, old_module_names():
            self.curriculum.load_state(pickle.load(f))
        self.schedule = self.low[R.PUSH].schedule  # type: ignore[assignment]
        for j, model in self.low.items():
            model.guide_actor = self._guide(j, self.schedule.guide[j])


def _forward(actor: th.nn.Module, obs) -> np.ndarray:
    with th.no_grad():
        x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
        return actor(x).numpy().reshape(-1)


def controller_from(high: DIOL, low: dict[int, PaesDDPG], caps: dict[int, int],
                    initiation_sets: bool = False, push_open: str = "way"
                    ) -> HierarchicalController:
    return HierarchicalController(high=high, actors={j: m.actor_action for j, m in low.items()},
                                  caps=dict(caps), initiation_sets=initiation_sets,
                                  push_open=push_open)


def schedule_for(cfg: TrainConfig, success, best=None) -> PaesSchedule:
    """Eqs. 5–6 from the stages' smoothed success with the run's constants and guide."""
    return paes_schedule(success, c_alpha=cfg.paes.c_alpha, c_sigma=cfg.paes.c_sigma, c_g=cfg.paes.c_g,
                         gamma_min=cfg.paes.gamma_min, gamma_max=cfg.paes.gamma_max, mastery=cfg.paes.mastery,
                         guide=cfg.paes.guide, best=best)


def build_low(cfg: TrainConfig, vec_env: DummyVecEnv, stage: int,
              schedule: PaesSchedule, cls: type[PaesDDPG] = PaesDDPG,
              **extra) -> PaesDDPG:
    """The low-level policy of option `stage`: SB3 DDPG + HER (`future`), PAES acting, an
    asymmetric actor-critic (the actor reads only the perceived observation and the goal)."""
    model = cls(
        AsymmetricPolicy, vec_env,
        learning_rate=cfg.low.lr, buffer_size=cfg.low.buffer_size,
        learning_starts=cfg.low.learning_starts, batch_size=cfg.low.batch_size, tau=cfg.low.tau,
        gamma=cfg.low.gamma, train_freq=1, gradient_steps=1,
        replay_buffer_class=HerBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=cfg.low.n_sampled_goal,
                                  goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=list(cfg.low.net)), seed=cfg.seed + 10 * stage,
        verbose=0, device="cpu", stage=stage, paes=method(cfg.method).paes, schedule=schedule,
        kappa=cfg.paes.kappa, plain_sigma=cfg.low.gaussian_sigma, explore_seed=cfg.seed + 1 + 10 * stage,
        **extra,
    )
    return sb3_adapter.silence(model)  # type: ignore[return-value]


def build_high(cfg: TrainConfig) -> DIOL:
    return DIOL(HIGH_OBS_DIM, hidden=tuple(cfg.high.net), lr=cfg.high.lr, gamma=cfg.high.gamma,
                tau=cfg.high.tau, batch_size=cfg.high.batch_size,
                buffer_size=cfg.high.buffer_size, seed=cfg.seed + 2, margin=cfg.high.margin)


def build_agent(cfg: TrainConfig, world: WorldConfig | None = None,
                start: LowLevelStart | None = None) -> Agent:
    """VGPA's agent for a run of `cfg` in `world` (default: the default world); its low-level
    models are of `start`'s class (`LowLevelStart.model_class`; none: PAES's DDPG)."""
    th.set_num_threads(cfg.run.torch_threads)
    scenes = pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios)
    env = make_option_env(cfg, scenes, world=world)
    env.reset(seed=cfg.seed)
    vec_env = DummyVecEnv([lambda: env])
    schedule = schedule_for(cfg, [0.0, 0.0])
    cls, extra = start.model_class(cfg) if start is not None else (PaesDDPG, {})
    low = {j: build_low(cfg, vec_env, j, schedule, cls, **extra) for j in OPTIONS}
    high = build_high(cfg)
    val, val_source = validation_scenarios(cfg, scenes)
    curriculum = StartCurriculum(cfg.curriculum.share if cfg.curriculum.enabled else 0.0,
                                 push=cfg.curriculum.push, midpush=cfg.curriculum.midpush)
    return Agent(cfg, env, vec_env, low, high, scenes, val, schedule, curriculum,
                 {j: None for j in OPTIONS}, val_source, cls)


