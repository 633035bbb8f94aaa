"""Algorithm 1 of the paper (VGPA), top to bottom in `train_vgpa` and its epoch, `_epoch`.

The numbered comments are the paper's line numbers. One epoch: D of its M2 episodes are
vision-guided (Eq. 3), each episode runs options until the trial ends (lines 3–22, in
`episode.run_episode`), DDPG+HER then DIOL update after it (lines 24–25); after the epoch a
greedy validation, the PAES schedule (Eqs. 5–6) and EMA(sr_h) for next epoch's D (line 27),
the database rows and a checkpoint.

Episodes are played `EPISODES_AT_ONCE` at a time with the same networks — one in this
process, one in the loop's twin (a forked copy kept for the run, `evaluation.parallel.Twin`)
— then stored and learnt from in their order, each as Algorithm 1 does after its episode
(`episode.play_episode`, `apply_episode`, `optimise`): the env, a millisecond a step, is
most of a run, and two cores step two envs. Each episode draws only from its own seed, so a
run is the same with one core or two.

The loop keeps `training.contract`: it reports through `sink` (database rows) and
`progress` (the display), so it knows neither SQL nor rich. A `KeyboardInterrupt` propagates
after the rows written so far; the caller marks the run KILLED, and `--resume` restarts the
interrupted epoch from the last checkpoint. The ablations `no-vg` and `no-paes` are this
loop with a switch off (`training.methods`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.utils import set_random_seed

from vgpa_cli.methods.vgpa.vision_guidance import pick_guided_episodes, vision_guided_episodes
from vgpa_cli.config import WorldConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.methods.vgpa.build import build_agent, schedule_for
from vgpa_cli.training.checkpoint import has_checkpoint, load_checkpoint, save_checkpoint
from vgpa_cli.training.config import TrainConfig
from vgpa_cli.training.methods import method
from vgpa_cli.training.contract import (
    Hooks, LoopState, LowLevelStart, Progress, Sink, ema, epoch_row, record_episode,
    record_epoch,
)
from vgpa_cli.evaluation.parallel import Twin, in_worker
from vgpa_cli.machine import cores
from vgpa_cli.methods.vgpa.curriculum import KINDS
from vgpa_cli.methods.vgpa.episode import (
    apply_episode, draw_spec, optimise, play_episodes, validate,
)

EPISODES_AT_ONCE = 2
"""Episodes played with the same networks before they are learnt from (in their order): two
cores, two envs. Fixed, not the number of cores: one core plays them one after the other and
stores the same."""


def epsilon_at(cfg: TrainConfig, epoch: int) -> float:
    """The high level's ε, linear from `epsilon[0]` at epoch 1 to `epsilon[1]` at the end."""
    start, end = cfg.high.epsilon
    frac = 0.0 if cfg.run.epochs <= 1 else (epoch - 1) / (cfg.run.epochs - 1)
    return start + (end - start) * frac


def demo_stats(agent) -> dict:
    """`vgpa-demo`: per option, the share of demonstration samples the Q-filter kept for
    behaviour cloning since the last epoch."""
    out = {}
    for j, m in agent.low.items():
        stats = getattr(m, "bc_stats", None)
        if stats and stats[1]:
            out[f"bc_kept_{R.OPTION_NAMES[j]}"] = stats[0] / stats[1]
            m.bc_stats = [0.0, 0]
    return out


def train_vgpa(cfg: TrainConfig, run_dir: Path, sink: Sink, progress: Progress | None = None,
               resume: bool = False, hooks: Hooks | None = None,
               world: WorldConfig | None = None,
               start: LowLevelStart | None = None) -> LoopState:
    """Train VGPA (or an ablation, by the config's switches) for `cfg.run.epochs` epochs; a
    method whose low level starts otherwise than from scratch brings its `start`."""
    hooks = hooks or Hooks()
    # -- seeding: one visible block (Python, NumPy, torch; the env through its resets)
    set_random_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    agent = build_agent(cfg, world, start)
    state = LoopState()
    if resume and has_checkpoint(run_dir):
        state, rng = load_checkpoint(run_dir, agent.env_rng, agent.load_parts)
    elif cfg.start is not None and cfg.start.from_run:  # π^H over another run's low level
        agent.take_low_level(Path(cfg.start.from_run))
    elif start is not None:  # e.g. vgpa-dagger: the low level learnt by DAgger first
        start.begin(agent, run_dir, getattr(progress, "note", None))
    if start is not None:
        start.attach(agent, run_dir)  # what a checkpoint does not hold (demonstrations)
    if progress:
        progress.start(cfg, state)
    twin = Twin(agent) if cores() > 1 and not in_worker() else None  # the second core's env
    try:
        for epoch in range(state.epoch + 1, cfg.run.epochs + 1):                # line 1
            _epoch(cfg, agent, state, epoch, rng, run_dir, sink, progress, hooks, twin)
    finally:
        if twin is not None:
            twin.close()
    return state


def _epoch(cfg: TrainConfig, agent, state: LoopState, epoch: int, rng: np.random.Generator,
           run_dir: Path, sink: Sink, progress: Progress | None, hooks: Hooks,
           twin: Twin | None) -> None:
    """One epoch of Algorithm 1: its M2 episodes (lines 2–25), then line 27."""
    named = method(cfg.method)
    guided_by_vision, paes, vg = named.vision_guidance, named.paes, cfg.vision_guidance
    t_epoch = time.perf_counter()
    m2 = cfg.run.episodes_per_epoch
    d = (vision_guided_episodes(epoch, state.ema_high, m2, alpha_max=vg.alpha_max,
                                alpha_min=vg.alpha_min, k=vg.k, tau0=vg.tau0, lam=vg.lam)
         if guided_by_vision else 0)                                    # Eq. 3
    guided = pick_guided_episodes(d, m2, rng)
    eps = epsilon_at(cfg, epoch)
    tried = {R.PUSH: 0, R.GRASP: 0}
    reached = {R.PUSH: 0, R.GRASP: 0}
    harvests, starts = 0, {"scenario": 0, **{kind: 0 for kind in KINDS}}
    for first in range(0, m2, EPISODES_AT_ONCE):                        # line 2
        ks = range(first, min(first + EPISODES_AT_ONCE, m2))
        specs = [draw_spec(agent, agent.train_scenes[int(rng.integers(
            len(agent.train_scenes)))], k in guided, rng) for k in ks]
        records = play_episodes(agent, twin, specs, eps)                # lines 3–22
        for k, record in zip(ks, records):
            apply_episode(agent, record, rng)
            result = record.result
            optimise(agent, result)                                     # lines 24–25
            for o in result.options:
                tried[o["option"]] += 1
                reached[o["option"]] += int(o["achieved"])
            harvests += result.success
            starts[result.start] += 1
            record_episode(state, epoch, k, m2, result, sink, progress, hooks)

    # -- line 27: validation, then the VG and PAES parameters for the next epoch
    val = validate(agent, twin)
    state.close_epoch(epoch, val["high_success"], cfg.run.ema_beta,
                      time.perf_counter() - t_epoch)
    old = agent.schedule
    stage_rate = [old.success[j] if v is None else v                    # S: greedy,
                  for j, v in enumerate(val["stage_success"])]          # vision-guided
    success = [ema(old.success[j], stage_rate[j], cfg.run.ema_beta) for j in (0, 1)]
    agent.set_schedule(schedule_for(cfg, success, best=old.best))       # Eqs. 5–6
    sch = agent.schedule
    schedule = None if not paes else dict(  # no schedule for the plain Gaussian
        alpha_push=sch.alpha[0], alpha_grasp=sch.alpha[1],
        sigma_push=sch.sigma[0], sigma_grasp=sch.sigma[1],
        gamma_push=sch.gamma[0], gamma_grasp=sch.gamma[1],
        s_push=sch.success[0], s_grasp=sch.success[1])
    row = epoch_row(epoch, val, state, vg_episodes=d, schedule=schedule, extra={
        "epsilon": eps, "observer": agent.observer_name, "val_source": agent.val_source, "val_stage_rate": stage_rate,
        "train_stage_rate": [reached[j] / tried[j] if tried[j] else None for j in (0, 1)],
        "train_success": harvests / m2, "guide": sch.guide, "starts": starts,
        "paes_modes": {R.OPTION_NAMES[j]: dict(m.mode_counts)
                       for j, m in agent.low.items()},
        "curriculum_pool": len(agent.curriculum.pool),
        "curriculum_widen": dict(agent.curriculum.widen), **demo_stats(agent)})
    save_checkpoint(run_dir, state, rng, agent.env_rng, agent.save_parts)
    record_epoch(state, row, sink, progress)
