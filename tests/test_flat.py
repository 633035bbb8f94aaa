"""Flat DDPG+HER baseline: one policy on the whole task, same loop contract as VGPA."""

from __future__ import annotations

import numpy as np
import pytest

from vgpa_cli.db.store import Store
from vgpa_cli.training.runner import resume_run, start_run
from test_hac import interrupt_at, smoke_cfg  # tests/ is on sys.path under pytest


def test_flat_smoke_run_writes_rows_and_resumes(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'r.db'}")
    cfg = smoke_cfg("flat")
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, store, tmp_path / "runs", hooks=interrupt_at(cfg.run.episodes_per_epoch + 2))
    rid = store.list_runs()[0].id
    resume_run(rid, store)
    run = store.get_run(rid)
    ep = store.epochs_frame([rid])
    episodes = store.episodes_frame(rid)
    assert run.status == "FINISHED" and run.method == "flat"
    assert ep["epoch"].tolist() == [1, 2] and ep["episodes_total"].tolist() == [3, 6]
    assert episodes["episode"].tolist() == list(range(6))
    assert (episodes["n_options"] == 0).all() and not episodes["vision_guided"].any()
    assert run.env_steps == int(episodes.steps.sum())
    from vgpa_cli.training.methods import controller_for_run
    ctl = controller_for_run(run)
    assert ctl.name == "flat"
    from vgpa_cli.policy.observation import OBS_DIM
    from vgpa_cli.envs.rewards import GOAL_DIM

    obs = {"observation": np.zeros(OBS_DIM, np.float32),
           "achieved_goal": np.zeros(GOAL_DIM, np.float32),
           "desired_goal": np.zeros(GOAL_DIM, np.float32)}
    a = ctl.act(type("E", (), {"option": 1})(), obs)
    assert a.shape == (5,) and np.all(np.abs(a) <= 1)


def test_flat_explores_with_plain_gaussian_only(tmp_path):
    from vgpa_cli.methods.flat.loop import build_flat_agent, run_flat_episode
    cfg = smoke_cfg('flat', low={"learning_starts": 0})
    agent = build_flat_agent(cfg)
    assert agent.low.paes is False
    success, reason, steps, _ = run_flat_episode(agent, agent.train_scenes[0], seed=3)
    # every step past warm-up is the actor plus N(0, σ²): no uniform or guided draws
    assert agent.low.mode_counts == {"uniform": 0, "guide": 0, "policy": steps}
    # every step went into HER's buffer, whatever the trial's outcome
    assert agent.low.replay_buffer.size() == steps
    assert (reason is None) == bool(success)


def test_flat_controller_runs_an_evaluation_trial():
    from vgpa_cli.methods.flat.agent import FlatController
    from vgpa_cli.evaluation.protocol import run_trial
    from vgpa_cli.methods.flat.loop import build_flat_agent
    agent = build_flat_agent(smoke_cfg("flat"))
    env = agent.env
    r = run_trial(env, FlatController(agent.low), agent.val_scenes[0], trial=0)
    assert_judged_trial(r, agent.cfg.run.max_steps)
    assert np.isfinite(r.harvest_time_s) and r.harvest_time_s >= r.sim_time_s
    # the trial is a function of scene and trial index: the greedy policy repeats it exactly
    again = run_trial(env, FlatController(agent.low), agent.val_scenes[0], trial=0)
    assert (again.success, again.failure_reason, again.steps) == (r.success, r.failure_reason,
                                                                  r.steps)


def assert_judged_trial(r, max_steps):
    """A trial the judge ended: within the step limit, and a success exactly when it has no
    failure reason (one of the judge's; a trial that used every step timed out)."""
    from vgpa_cli.sim.outcome import FAILURE_REASONS

    assert 1 <= r.steps <= max_steps
    assert (r.success == 1) == (r.failure_reason is None)
    assert r.failure_reason in (None, *FAILURE_REASONS)
    if r.steps < max_steps:
        assert r.failure_reason != "timeout"
