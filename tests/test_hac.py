"""HAC baseline: goal space, per-dimension test, bounded critic, hindsight transitions."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from vgpa_cli.methods.hac.agent import (
    CLEAR, GOAL_DIM, BoundedCritic, HACAgent, HACConfig, achieved_subgoal, goal_reached,
    goal_reward, hindsight_goal_indices, task_goal,
)
from vgpa_cli.config import TaskConfig
from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT

TASK = TaskConfig()


def obs_with(ee=(0.0, 0.0, -0.09), obstacles=()):
    o = np.zeros(OBS_DIM, dtype=np.float32)
    o[OBS_LAYOUT["ee_minus_target"]] = ee
    base = OBS_LAYOUT["obstacles_minus_target"].start
    for k, q in enumerate(obstacles):
        o[base + 4 * k: base + 4 * k + 4] = (*q, 1.0)
    return o


def test_goal_space_is_ee_offset_and_nearest_obstacle_in_the_roi_band():
    # (0.03, 0.04) from the axis at 20 mm below: lateral 0.05; one above the band is ignored
    o = obs_with(ee=(0.01, -0.02, -0.05),
                 obstacles=[(0.03, 0.04, -0.02, ), (0.005, 0.0, 0.05)])
    g = achieved_subgoal(o, TASK)
    assert g == pytest.approx([0.01, -0.02, -0.05, 0.05], abs=1e-6)
    # nothing within the band reads CLEAR; one far out is capped at CLEAR
    assert achieved_subgoal(obs_with(), TASK)[3] == pytest.approx(CLEAR)
    assert achieved_subgoal(obs_with(obstacles=[(0.09, 0.0, -0.03)]), TASK)[3] == \
        pytest.approx(CLEAR)


def test_per_dimension_threshold_and_sparse_reward():
    thr = (0.01, 0.01, 0.01, 0.02)
    goal = task_goal()
    # 9 mm on every axis: the cube test passes; the obstacle 41 mm out is within 60 ± 20
    inside = np.array([0.009, -0.009, 0.009, 0.041])
    outside_x = np.array([0.011, 0.0, 0.0, 0.06])  # 11 mm on x fails, whatever the rest
    in_roi = np.array([0.0, 0.0, 0.0, 0.035])  # obstacle still in the 40 mm ROI
    batch = np.stack([inside, outside_x, in_roi])
    assert goal_reached(batch, goal, thr).tolist() == [True, False, False]
    assert goal_reward(batch, goal, thr).tolist() == [0.0, -1.0, -1.0]


def test_critic_is_bounded_to_minus_h_zero():
    critic = BoundedCritic(6, horizon=20, net_arch=(8,))
    with th.no_grad():
        for p in critic.parameters():
            p.mul_(100.0)  # saturate the sigmoid both ways
        q = critic(th.randn(256, 6) * 100)
    assert float(q.min()) >= -20.0 and float(q.max()) <= 0.0
    assert float(q.min()) < -19.0 and float(q.max()) > -1.0


def test_hindsight_goals_always_include_the_window_end():
    rng = np.random.default_rng(0)
    for t in range(5):
        idx = hindsight_goal_indices(5, t, 4, rng)
        assert idx[0] == 4 and len(idx) == 4 and all(t <= i < 5 for i in idx)
    assert hindsight_goal_indices(3, 3, 2, rng) == []


class PointEnv:
    """The cup as a point that moves by action × 10 mm, no fruit: HAC's bookkeeping in a world
    whose achieved states are known by hand."""

    class _Scen:
        id, level = "point", "slight"

    def __init__(self, max_steps=12):
        self.unwrapped = self
        self.scenario = self._Scen()
        self.max_steps = max_steps

    def reset(self, seed=None, options=None):
        self.ee = np.array([0.0, 0.0, -0.05])
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.ee = self.ee + 0.01 * np.asarray(action[:3], dtype=float)
        self.t += 1
        trunc = self.t >= self.max_steps
        info = {"harvest_success": False, "failure_reason": "timeout" if trunc else None}
        return self._obs(), -1.0, False, trunc, info

    def _obs(self):
        return {"observation": obs_with(ee=self.ee)}


def test_episode_stores_real_hindsight_goal_action_and_penalty_transitions():
    cfg = HACConfig(horizon_low=4, horizon_high=3, hindsight_goals=2, batch_size=10_000,
                    subgoal_test_rate=1.0, random_action_rate=0.0)
    th.manual_seed(0)
    agent = HACAgent(cfg, TASK, seed=0)
    ep = agent.run_episode(PointEnv(max_steps=12), train=True)
    # every sub-goal tested (λ = 1): the low level is greedy; 3 windows × 4 steps
    assert ep.steps == 12 and ep.subgoals == 3 and ep.tested == 3
    missed = ep.subgoals - ep.subgoals_reached
    assert ep.test_penalties == missed
    # low: every step once for its sub-goal and twice relabelled; high: same per sub-goal,
    # plus one −H penalty per missed tested sub-goal
    assert agent.low.buffer.size() == 12 * (1 + 2)
    assert agent.high.buffer.size() == 3 * (1 + 2) + missed
    hb = agent.high.buffer
    rewards = hb.rewards[:hb.size(), 0]
    assert (rewards == -float(cfg.horizon_high)).sum() == missed
    # hindsight action: the high level's real transitions (stored after the penalties, which
    # are written as each window ends) carry the goal-space point each window reached. Window 1
    # ends at low step 4, whose next state is in low rows 9–11 (3 rows per step).
    lb = agent.low.buffer
    ee_end = lb.next_observations[9, 0, :3] / cfg.input_scale
    level = agent.high
    real = hb.actions[missed, 0]
    action = level.mid + level.half * real
    assert ep.subgoals_reached == 0  # an untrained low level (seeded) reaches none
    assert action[:3] == pytest.approx(ee_end, abs=1e-5)
    assert action[3] == pytest.approx(CLEAR, abs=1e-5)  # no fruit: lateral = CLEAR
    # the stored state under the last relabelled goal: the reward is 0 only where reached
    assert set(np.unique(lb.rewards[:lb.size(), 0])) <= {0.0, -1.0}
    # a hindsight goal equal to the window's own end is reached by its last step
    assert (lb.rewards[:lb.size(), 0] == 0.0).sum() >= 3


def test_greedy_episode_stores_nothing():
    agent = HACAgent(HACConfig(horizon_low=4, horizon_high=3), TASK, seed=1)
    ep = agent.run_episode(PointEnv(max_steps=12), train=False)
    assert ep.tested == 0 and agent.low.buffer.size() == 0 and agent.high.buffer.size() == 0


def test_state_dict_round_trip_gives_identical_actions():
    a = HACAgent(HACConfig(net_arch=(16,)), TASK, seed=0)
    b = HACAgent(HACConfig(net_arch=(16,)), TASK, seed=5)
    b.load_state_dict(a.state_dict())
    s = obs_with(ee=(0.01, 0.0, -0.04))
    assert np.allclose(a.propose(s), b.propose(s))
    sg = a.propose(s)
    assert np.allclose(a.act_greedy(s, sg), b.act_greedy(s, sg))


# ---------------------------------------------------------------------------- the loop
def smoke_cfg(method, **kw):
    """The smoke preset on ground-truth state (the noise model is perception's to test)."""
    from vgpa_cli.training.methods import method_config
    return method_config(method, "smoke", **{**kw, "run": {"observer": "state",
                                                            **kw.get("run", {})}})


def interrupt_at(n):
    """A hook that stops the run (like Ctrl-C) once `n` episodes are done."""
    from vgpa_cli.training.contract import Hooks

    def hook(state):
        if state.episode >= n:
            raise KeyboardInterrupt
    return Hooks(after_episode=hook)


def test_hac_smoke_run_writes_rows_and_resumes(tmp_path):
    from vgpa_cli.db.store import Store
    from vgpa_cli.training.runner import resume_run, start_run
    store = Store(f"sqlite:///{tmp_path / 'r.db'}")
    cfg = smoke_cfg("hac")
    from vgpa_cli.training.methods import method

    assert method("hac").vision_guidance is False and method("hac").paes is False
    with pytest.raises(KeyboardInterrupt):  # killed in epoch 2, after its first episode
        start_run(cfg, store, tmp_path / "runs", hooks=interrupt_at(cfg.run.episodes_per_epoch + 1))
    rid = store.list_runs()[0].id
    assert store.get_run(rid).status == "KILLED"
    assert len(store.episodes_frame(rid)) == cfg.run.episodes_per_epoch + 1
    resume_run(rid, store)
    run = store.get_run(rid)
    ep = store.epochs_frame([rid])
    episodes = store.episodes_frame(rid)
    assert run.status == "FINISHED" and run.method == "hac"
    assert ep["epoch"].tolist() == [1, 2]
    # the interrupted epoch was redone from the epoch-1 checkpoint: 3 + 3 episodes, no gaps
    assert ep["episodes_total"].tolist() == [3, 6]
    assert episodes["episode"].tolist() == list(range(6))
    assert episodes["epoch"].tolist() == [1, 1, 1, 2, 2, 2]
    assert ep["vg_episodes"].tolist() == [0, 0] and ep["alpha_push"].isna().all()
    assert ep["high_success"].between(0, 1).all() and ep["low_success"].between(0, 1).all()
    assert run.env_steps == int(ep["env_steps_total"].iloc[-1]) == int(episodes.steps.sum())
    # the checkpoint alone rebuilds the greedy HAC for `vgpa eval --run`
    from vgpa_cli.training.methods import controller_for_run
    from vgpa_cli.evaluation.protocol import run_trial
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
    ctl = controller_for_run(run)
    assert ctl.name == "hac" and ctl.agent.cfg.horizon_high == 2  # ⌈30 smoke steps / 20⌉
    env = StrawberryHarvestEnv("scenarios/train", max_steps=cfg.run.max_steps)
    scen = env.scenarios[0]
    r = run_trial(env, ctl, scen, trial=0)
    from test_flat import assert_judged_trial
    assert_judged_trial(r, cfg.run.max_steps)


def test_checkpoint_keeps_only_the_filled_buffer_and_restores_it(tmp_path):
    from vgpa_cli.training.checkpoint import load_checkpoint, save_checkpoint
    from vgpa_cli.training.contract import LoopState
    from vgpa_cli.methods.hac.loop import load_hac_parts, save_hac_parts
    cfg = HACConfig(horizon_low=4, horizon_high=3, buffer_size=100_000, net_arch=(8,))
    agent = HACAgent(cfg, TASK, seed=0)
    env = PointEnv(max_steps=12)
    env.np_random = np.random.default_rng(0)  # what the loop saves of a real env
    agent.run_episode(env, train=True)
    n = agent.low.buffer.size()
    folder = save_checkpoint(tmp_path, LoopState(epoch=1, episode=1), np.random.default_rng(1),
                             env.np_random, lambda f: save_hac_parts(agent, f))
    # 100 000 slots × 35 floats preallocated would be ~28 MB a level; the filled part is tiny
    assert (folder / "hac_buffers.npz").stat().st_size < 200_000
    other = HACAgent(cfg, TASK, seed=9)
    state, _ = load_checkpoint(tmp_path, env.np_random, lambda f: load_hac_parts(other, f))
    assert state.epoch == 1 and other.low.buffer.size() == n
    assert np.array_equal(other.low.buffer.observations[:n], agent.low.buffer.observations[:n])
    assert other.high.buffer.pos == agent.high.buffer.pos
