"""Training loop of the HAC baseline (`vgpa train --method hac`), under `training.contract`.

Same env, same scenes, same world, same budget (`TrainConfig`'s epochs × episodes × steps),
same sink rows, same validation scenes and seeds, same epoch-end checkpoint (`LoopState`
counters, RNGs, atomic swap) as Algorithm 1, so a HAC run resumes, sweeps and reports like a
VGPA run. What HAC does within an episode is `methods.hac.agent.HACAgent.run_episode`.

Shared knobs come from `TrainConfig` (learning rate, batch, nets, discount, τ, buffer, update
ratio); HAC's own (H, λ, thresholds, sub-goal bounds) are `HACConfig`'s defaults.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.utils import set_random_seed

from vgpa_cli.methods.hac.agent import HACAgent, HACConfig, horizon_for, task_goal
from vgpa_cli.config import WorldConfig
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.training.build import make_harvest_env, pick_scenarios, validation_scenarios
from vgpa_cli.training.checkpoint import has_checkpoint, load_checkpoint, save_checkpoint
from vgpa_cli.training.config import TrainConfig
from vgpa_cli.training.contract import (
    EpisodeResult, Hooks, LoopState, Progress, Sink, epoch_row, record_episode, record_epoch,
    validation_seed,
)


def hac_config(cfg: TrainConfig) -> HACConfig:
    """HAC's hyper-parameters for a run: the knobs VGPA's low level also has, taken from the
    run's config so both meet one budget; HAC's own at their defaults."""
    base = HACConfig()
    h_low = min(base.horizon_low, cfg.run.max_steps)
    return HACConfig(
        horizon_low=h_low, horizon_high=horizon_for(cfg.run.max_steps, h_low),
        net_arch=tuple(cfg.low.net), lr=cfg.low.lr, batch_size=cfg.low.batch_size,
        buffer_size=min(cfg.low.buffer_size, cfg.high.buffer_size * 4),
        gamma=cfg.low.gamma, tau=cfg.low.tau,
        # the same gradient steps per env step as VGPA's low level, per level, per episode
        gradient_steps=max(1, math.ceil(cfg.low.update_ratio * cfg.run.max_steps)),
        noise_low=cfg.low.gaussian_sigma, noise_high=cfg.low.gaussian_sigma)


def validate_hac(agent: HACAgent, env: StrawberryHarvestEnv, scenes) -> dict[str, float]:
    """Greedy validation on VGPA's validation scenes and seeds: harvests (high level) and
    sub-goals reached within H (low level)."""
    wins = proposed = reached = 0

    def one(s):
        return agent.run_episode(env, {"scenario": s}, train=False, seed=validation_seed(s))

    for ep in trial_map(one, scenes):  # in workers, with the outcomes of one process
        wins += int(ep.success)
        proposed += ep.subgoals
        reached += ep.subgoals_reached
    return {"high_success": wins / len(scenes),
            "low_success": reached / proposed if proposed else 0.0}


def train_hac(cfg: TrainConfig, run_dir: Path, sink: Sink, progress: Progress | None = None,
              resume: bool = False, hooks: Hooks | None = None,
              world: WorldConfig | None = None, start: None = None) -> LoopState:
    """Train the two-level HAC baseline for `cfg.run.epochs` epochs of `cfg.run.episodes_per_epoch`."""
    hooks = hooks or Hooks()
    # -- seeding: one visible block (Python, NumPy, torch; the env through its resets)
    set_random_seed(cfg.seed)
    th.set_num_threads(cfg.run.torch_threads)
    rng = np.random.default_rng(cfg.seed)
    scenes = pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios)
    val_scenes, _ = validation_scenarios(cfg, scenes)
    env = make_harvest_env(cfg, scenes, world)
    env.reset(seed=cfg.seed)
    agent = HACAgent(hac_config(cfg), env.cfg.task, seed=cfg.seed + 1)
    state = LoopState()
    if resume and has_checkpoint(run_dir):
        state, rng = load_checkpoint(run_dir, env.np_random,
                                     lambda folder: load_hac_parts(agent, folder))
    if progress:
        progress.start(cfg, state)

    for epoch in range(state.epoch + 1, cfg.run.epochs + 1):
        t_epoch = time.perf_counter()
        m2 = cfg.run.episodes_per_epoch
        harvests = subgoals = reached = tested = penalties = 0
        for k in range(m2):
            scene = scenes[int(rng.integers(len(scenes)))]
            ep = agent.run_episode(env, {"scenario": scene}, train=True,
                                   seed=int(rng.integers(2**31 - 1)))
            harvests += int(ep.success)
            subgoals += ep.subgoals
            reached += ep.subgoals_reached
            tested += ep.tested
            penalties += ep.test_penalties
            result = EpisodeResult(scene, False, task_goal(), int(ep.success),
                                   ep.failure_reason, ep.steps, [])
            record_episode(state, epoch, k, m2, result, sink, progress, hooks)

        val = validate_hac(agent, env, val_scenes)
        state.close_epoch(epoch, val["high_success"], cfg.run.ema_beta,
                          time.perf_counter() - t_epoch)
        row = epoch_row(epoch, val, state, {
            "train_success": harvests / m2,
            "train_subgoals_reached": reached / subgoals if subgoals else 0.0,
            "subgoals_tested": tested, "test_penalties": penalties})
        save_checkpoint(run_dir, state, rng, env.np_random,
                        lambda folder: save_hac_parts(agent, folder))
        record_epoch(state, row, sink, progress)
    return state


# ---------------------------------------------------------------------------- checkpoints
# What a checkpoint holds of HAC (`training.checkpoint` writes the rest): both levels' nets,
# optimisers and exploration generator in `hac.pt` (which alone rebuilds the greedy agent
# for `vgpa eval --run`), and the filled part of both replay buffers.
def save_hac_parts(agent: HACAgent, folder: Path) -> None:
    th.save(agent.state_dict(), folder / "hac.pt")
    np.savez(folder / "hac_buffers.npz", **{f"{name}.{k}": v
                                             for name, b in agent.buffers().items()
                                             for k, v in _filled(b).items()})


def load_hac_parts(agent: HACAgent, folder: Path) -> None:
    agent.load_state_dict(th.load(folder / "hac.pt", weights_only=False))
    with np.load(folder / "hac_buffers.npz") as data:
        for name, b in agent.buffers().items():
            _refill(b, {k.split(".", 1)[1]: data[k] for k in data.files
                        if k.startswith(name + ".")})


# Only the filled part of a replay buffer is written: SB3 pickles its whole preallocated
# arrays (hundreds of MB for a mostly empty buffer at every epoch end).
_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _filled(buffer) -> dict[str, np.ndarray]:
    n = buffer.size()
    out = {k: getattr(buffer, k)[:n] for k in _FIELDS}
    out["pos_full"] = np.array([buffer.pos, int(buffer.full)])
    return out


def _refill(buffer, data: dict[str, np.ndarray]) -> None:
    n = len(data["rewards"])
    for k in _FIELDS:
        getattr(buffer, k)[:n] = data[k]
    buffer.pos, buffer.full = int(data["pos_full"][0]), bool(data["pos_full"][1])
