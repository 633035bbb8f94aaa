"""Training loop of the flat DDPG+HER baseline (`vgpa train --method flat`), under
`training.contract`.

The same epochs × episodes × steps, scenes, world, validation scenes and seeds, sink rows and
epoch-end checkpoint as Algorithm 1; the checkpoint holds the SB3 model with its HER buffer
(the same files as VGPA's low level) and no high level.

A trial is one HER episode. Only a harvest is a terminal; a failure or the time limit is
stored as a truncation so it bootstraps — with −1 per step a terminal failure would be
worth more than carrying on (the same choice as VGPA's option env).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv

from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.methods.flat.agent import FlatController, build_flat
from vgpa_cli.policy.observation import HARVEST_GOAL
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.config import WorldConfig
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.training.build import make_harvest_env, pick_scenarios, validation_scenarios
from vgpa_cli.training.checkpoint import has_checkpoint, load_checkpoint, save_checkpoint
from vgpa_cli.training.config import TrainConfig
from vgpa_cli.training.contract import (
    EpisodeResult, Hooks, LoopState, Progress, Sink, epoch_row, record_episode, record_epoch,
    validation_seed,
)


@dataclass
class FlatAgent:
    """The flat model, the env it trains in, and the run's scenes."""

    cfg: TrainConfig
    env: StrawberryHarvestEnv
    vec_env: DummyVecEnv
    low: PaesDDPG
    train_scenes: list[Scenario]
    val_scenes: list[Scenario]

    def save_parts(self, folder: Path) -> None:
        """What a checkpoint holds of the flat method: the model and its HER buffer."""
        sb3.save_model(self.low, folder)

    def load_parts(self, folder: Path) -> None:
        self.low = sb3.load_model(PaesDDPG, folder, self.vec_env)  # type: ignore[assignment]


def build_flat_agent(cfg: TrainConfig, world: WorldConfig | None = None) -> FlatAgent:
    th.set_num_threads(cfg.run.torch_threads)
    scenes = pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios)
    env = make_harvest_env(cfg, scenes, world)
    env.reset(seed=cfg.seed)
    model, vec_env = build_flat(
        env, lr=cfg.low.lr, buffer_size=cfg.low.buffer_size,
        learning_starts=cfg.low.learning_starts, batch_size=cfg.low.batch_size, tau=cfg.low.tau,
        gamma=cfg.low.gamma, net=tuple(cfg.low.net), n_sampled_goal=cfg.low.n_sampled_goal,
        sigma=cfg.low.gaussian_sigma, seed=cfg.seed)
    return FlatAgent(cfg, env, vec_env, model, scenes, validation_scenarios(cfg, scenes)[0])


def run_flat_episode(agent: FlatAgent, scenario: Scenario, seed: int) -> tuple[int, str | None,
                                                                               int, bool]:
    """One exploring trial, every transition into HER's buffer. Returns (harvested, failure
    reason, steps, goal reached at some step)."""
    env, model, cfg = agent.env, agent.low, agent.cfg
    obs, info = env.reset(seed=seed, options={"scenario": scenario})
    steps, reached = 0, False
    while True:
        action, buffer_action = sb3.behaviour_action(model, obs, cfg.low.learning_starts)
        next_obs, reward, term, trunc, info = env.step(action)
        steps += 1
        reached |= reward == 0.0
        done = bool(term or trunc)
        sb3.store_transition(model, obs, next_obs, buffer_action, reward, done,
                             {"TimeLimit.truncated": done and not info["harvest_success"]})
        obs = next_obs
        if done:
            return int(bool(info["harvest_success"])), info["failure_reason"], steps, reached


def validate_flat(agent: FlatAgent) -> dict[str, float]:
    """Greedy validation on the fixed scenes: harvests, and trials where the policy's one goal
    (the grasp pose of Eqs. 9–10) was reached at some step — the flat 'low level'."""
    env, ctl = agent.env, FlatController(agent.low)

    def one(s) -> tuple[bool, bool]:
        obs, info = env.reset(seed=validation_seed(s), options={"scenario": s})
        ctl.begin_trial(env)
        hit = False
        while True:
            obs, reward, term, trunc, info = env.step(ctl.act(env, obs))
            hit |= reward == 0.0
            if term or trunc:
                break
        return bool(info["harvest_success"]), hit

    wins = reached = 0
    for won, hit in trial_map(one, agent.val_scenes):  # in workers, as in one process
        wins += int(won)
        reached += int(hit)
    n = len(agent.val_scenes)
    return {"high_success": wins / n, "low_success": reached / n}


def train_flat(cfg: TrainConfig, run_dir: Path, sink: Sink, progress: Progress | None = None,
               resume: bool = False, hooks: Hooks | None = None,
               world: WorldConfig | None = None, start: None = None) -> LoopState:
    """Train the flat DDPG+HER baseline for `cfg.run.epochs` epochs."""
    hooks = hooks or Hooks()
    set_random_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    agent = build_flat_agent(cfg, world)
    state = LoopState()
    if resume and has_checkpoint(run_dir):
        state, rng = load_checkpoint(run_dir, agent.env.np_random, agent.load_parts)
    if progress:
        progress.start(cfg, state)
    for epoch in range(state.epoch + 1, cfg.run.epochs + 1):
        t_epoch = time.perf_counter()
        m2 = cfg.run.episodes_per_epoch
        harvests = reached = 0
        for k in range(m2):
            scene = agent.train_scenes[int(rng.integers(len(agent.train_scenes)))]
            success, reason, steps, hit = run_flat_episode(agent, scene,
                                                           int(rng.integers(2**31 - 1)))
            sb3.train_after_episode(agent.low, steps, cfg.low.update_ratio, cfg.low.batch_size,
                                    cfg.low.learning_starts)
            harvests += success
            reached += int(hit)
            result = EpisodeResult(scene, False, HARVEST_GOAL.copy(), success, reason, steps, [])
            record_episode(state, epoch, k, m2, result, sink, progress, hooks)
        val = validate_flat(agent)
        state.close_epoch(epoch, val["high_success"], cfg.run.ema_beta,
                          time.perf_counter() - t_epoch)
        row = epoch_row(epoch, val, state, {
            "train_success": harvests / m2, "train_goal_reached": reached / m2, "levels": 1})
        save_checkpoint(run_dir, state, rng, agent.env.np_random, agent.save_parts)
        record_epoch(state, row, sink, progress)
    return state
