"""The VGPA agent's pieces: Eqs. 3–6 against hand-worked numbers, DIOL's target, the option
env, PAES inside SB3's action sampling, the greedy controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

import vgpa_cli  # noqa: F401
from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.rl import paes as P
from vgpa_cli.methods.vgpa.diol import DIOL, diol_target
from vgpa_cli.envs.options import OptionEnv
from vgpa_cli.policy.observation import GOAL_SCALE, HIGH_OBS_DIM, high_level_obs, scale_obs
from vgpa_cli.methods.vgpa.vision_guidance import (
    pick_guided_episodes, sigmoid, vision_guided_episodes,
)
from vgpa_cli.training.contract import ema
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT

th.set_num_threads(1)  # as training does: the machine's 2 cores are shared
VG = dict(alpha_max=0.9, alpha_min=0.1, k=0.5, tau0=10.0, lam=1.0)


# ---------------------------------------------------------------------------- Eq. 3
def test_eq3_at_the_inflection_with_no_success():
    # τ = τ0: σ = 0.5 → ratio = 0.9 − 0.8·0.5 = 0.5; e^0 = 1; 0.5·100 = 50
    assert vision_guided_episodes(10, 0.0, 100, **VG) == 50


def test_eq3_success_cuts_the_guided_share():
    # ratio 0.5 as above; e^(−1·0.5) = 0.60653 → 0.5·0.60653·100 = 30.33 → 30
    assert vision_guided_episodes(10, 0.5, 100, **VG) == 30
    # full success: e^(−1) = 0.36788 → 18.39 → 18
    assert vision_guided_episodes(10, 1.0, 100, **VG) == 18


def test_eq3_early_and_late_epochs():
    # τ = 0: σ(−5) = 0.0066929 → ratio = 0.9 − 0.8·0.0066929 = 0.894646 → 89.46 → 89
    assert vision_guided_episodes(0, 0.0, 100, **VG) == 89
    # τ = 30: σ(10) = 0.9999546 → ratio = 0.1000363 → 10.0036 → 10
    assert vision_guided_episodes(30, 0.0, 100, **VG) == 10
    # M2 = 4 at the inflection: 0.5·4 = 2 exactly (no float floor to 1)
    assert vision_guided_episodes(10, 0.0, 4, **VG) == 2


def test_sigmoid_ema_and_guided_pick():
    assert sigmoid(0.0) == 0.5
    assert sigmoid(-800.0) == pytest.approx(0.0) and sigmoid(800.0) == pytest.approx(1.0)
    assert ema(0.2, 1.0, 0.7) == pytest.approx(0.7 * 0.2 + 0.3)  # 0.44
    picked = pick_guided_episodes(3, 10, np.random.default_rng(0))
    assert len(picked) == 3 and all(0 <= i < 10 for i in picked)
    assert pick_guided_episodes(0, 10, np.random.default_rng(0)) == set()


# ---------------------------------------------------------------------------- Eqs. 4–6
def test_eq5_exploration_shrinks_with_success():
    a, s = P.update_exploration(0.25, c_alpha=0.4, c_sigma=0.2)
    assert a == pytest.approx(0.3) and s == pytest.approx(0.15)  # 0.4·0.75, 0.2·0.75
    assert P.update_exploration(1.0, 0.4, 0.2) == (0.0, 0.0)


def test_eq6_guiding_probability():
    # c_g·(S_g − S_j) = 0.5·(0.9 − 0.3) = 0.3, inside [0.05, 0.4]
    assert P.guiding_probability(0.9, 0.3, 0.5, 0.05, 0.4) == pytest.approx(0.3)
    # gap 0.9 → 0.45, clipped to γ_max 0.4
    assert P.guiding_probability(1.0, 0.1, 0.5, 0.05, 0.4) == pytest.approx(0.4)
    # the current stage ahead of the guide: (·)₊ = 0 → γ_min
    assert P.guiding_probability(0.8, 0.9, 0.5, 0.05, 0.4) == pytest.approx(0.05)
    # nothing mastered: no guidance at all
    assert P.guiding_probability(None, 0.1, 0.5, 0.05, 0.4) == 0.0


def test_paes_schedule_for_both_stages():
    # S = (push 0.2, grasp 0.9), mastery 0.8: grasp is mastered and guides push;
    # push is not, so grasp has no guide.
    sch = P.paes_schedule([0.2, 0.9], c_alpha=0.5, c_sigma=0.3, c_g=0.5, gamma_min=0.0,
                          gamma_max=0.3, mastery=0.8)
    assert sch.guide == [1, None]
    np.testing.assert_allclose(sch.alpha, [0.4, 0.05])       # 0.5·0.8, 0.5·0.1
    np.testing.assert_allclose(sch.sigma, [0.24, 0.03])      # 0.3·0.8, 0.3·0.1
    np.testing.assert_allclose(sch.gamma, [0.3, 0.0])        # min(0.5·0.7, 0.3), none
    assert P.highest_mastered_stage([0.9, 0.95], 0, 0.8) == 1
    assert P.highest_mastered_stage([0.9, 0.95], 1, 0.8) == 0
    assert P.highest_mastered_stage([0.1, 0.2], 1, 0.8) is None


def test_eq4_branches():
    assert P.paes_mode(0.05, alpha=0.1, gamma=0.2) == P.UNIFORM
    assert P.paes_mode(0.15, alpha=0.1, gamma=0.2) == P.GUIDE
    assert P.paes_mode(0.35, alpha=0.1, gamma=0.2) == P.POLICY
    rng = np.random.default_rng(0)
    cur, guide = np.full(5, 0.5, np.float32), np.full(5, -0.5, np.float32)
    # σ = 0: the policy branch is the policy's action exactly, the guide branch the guide's
    a, mode = P.paes_action(rng, cur, guide, alpha=0.0, gamma=0.0, sigma=0.0, kappa=0.5)
    assert mode == P.POLICY and np.array_equal(a, cur)
    a, mode = P.paes_action(rng, cur, guide, alpha=0.0, gamma=1.0, sigma=0.0, kappa=0.5)
    assert mode == P.GUIDE and np.array_equal(a, guide)
    # no guide: its probability falls to the policy
    _, mode = P.paes_action(rng, cur, None, alpha=0.0, gamma=1.0, sigma=0.0, kappa=0.5)
    assert mode == P.POLICY


def test_eq4_frequencies_and_noise_scales():
    rng = np.random.default_rng(1)
    cur, guide = np.zeros(5, np.float32), np.zeros(5, np.float32)
    modes, guided, own = [], [], []
    for _ in range(20000):
        a, m = P.paes_action(rng, cur, guide, alpha=0.2, gamma=0.3, sigma=0.1, kappa=0.5)
        modes.append(m)
        (guided if m == P.GUIDE else own if m == P.POLICY else []).append(a)
    f = {m: modes.count(m) / len(modes) for m in (P.UNIFORM, P.GUIDE, P.POLICY)}
    assert f[P.UNIFORM] == pytest.approx(0.2, abs=0.015)
    assert f[P.GUIDE] == pytest.approx(0.3, abs=0.015)
    assert f[P.POLICY] == pytest.approx(0.5, abs=0.015)
    assert np.std(guided) == pytest.approx(0.05, rel=0.05)   # κσ = 0.5·0.1
    assert np.std(own) == pytest.approx(0.1, rel=0.05)       # σ


# ---------------------------------------------------------------------------- DIOL
def test_diol_target_intra_option_and_double_min():
    # two transitions, γ = 0.9, two options
    q1 = np.array([[-2.0, -1.0], [-3.0, -4.0]])
    q2 = np.array([[-2.5, -0.5], [-1.0, -5.0]])
    y = diol_target(reward=np.array([-1.0, -1.0]), done=np.array([0.0, 0.0]),
                    ended=np.array([0.0, 1.0]), option=np.array([0, 1]),
                    q1_next=q1, q2_next=q2, gamma=0.9)
    # row 0 continues option 0: min(−2, −2.5) = −2.5 → −1 + 0.9·(−2.5) = −3.25
    # row 1 ended: max per net (−3, −1) → min = −3 → −1 − 2.7 = −3.7
    np.testing.assert_allclose(np.asarray(y), [-3.25, -3.7])
    # done: the reward alone; the clamp: nothing below −1/(1−γ) = −10, nothing above 0
    y = diol_target(np.array([0.0, -1.0]), np.array([1.0, 0.0]), np.array([0.0, 0.0]),
                    np.array([0, 0]), np.full((2, 2), -50.0), np.full((2, 2), -50.0), 0.9)
    np.testing.assert_allclose(np.asarray(y), [0.0, -10.0])


def test_diol_learns_which_option_a_state_wants():
    """A two-state toy: in state A option 0 reaches the goal (r = 0, done), option 1 costs
    −1 and stays; DIOL must prefer option 0 in A and have Q(A, 1) ≈ −1 + γ·0 = −1."""
    agent = DIOL(obs_dim=2, hidden=(16,), lr=2e-2, gamma=0.9, batch_size=32, seed=0)
    a, goal = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    for _ in range(200):
        agent.store(a, goal, 0, 0.0, a, ended=True, done=True)
        agent.store(a, goal, 1, -1.0, a, ended=True, done=False)
    agent.train(150)
    q = agent.values(a, goal)
    assert agent.greedy(a, goal) == 0
    assert q[0] == pytest.approx(0.0, abs=0.1) and q[1] == pytest.approx(-1.0, abs=0.15)


# ---------------------------------------------------------------------------- option env
def test_option_env_episodes_keep_the_world():
    base = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle(offset_x=0.004)])])
    env = OptionEnv(base, push_cap=3, grasp_cap=50)
    obs, _ = env.reset(seed=0, options={"option": R.PUSH})
    assert obs["desired_goal"][R.PUSH] == 1.0
    assert obs["desired_goal"][R.I_OFFSET] == pytest.approx(0.0425 * 20)  # scaled goal
    for k in range(3):
        obs, r, term, trunc, info = env.step(np.array([0, 0, 1, 0, 0], np.float32))
    assert trunc and not term and info["option_capped"] and not env.trial_over
    ee = base.world_state.ee.copy()
    obs, _ = env.reset(options={"option": R.GRASP})          # same trial, next option
    assert np.array_equal(base.world_state.ee, ee) and base.world.step_count == 3
    assert obs["desired_goal"][R.GRASP] == 1.0
    # compute_reward on scaled goals is Eqs. 8–10 on the unscaled ones
    a = R.achieved_goal(R.PUSH, 0.041, [0, 0, 0], 0.0) * GOAL_SCALE
    d = R.desired_goal(R.PUSH, base.cfg.task) * GOAL_SCALE
    assert env.compute_reward(a, d, {}) == 0.0
    a2 = R.achieved_goal(R.PUSH, 0.030, [0, 0, 0], 0.0) * GOAL_SCALE
    np.testing.assert_allclose(env.compute_reward(np.stack([a, a2]), np.stack([d, d]), {}),
                               [0.0, -0.7])


def test_harvest_ends_the_option_as_terminated():
    base = StrawberryHarvestEnv(scenarios=[make_scenario()])
    env = OptionEnv(base, push_cap=10, grasp_cap=200)
    env.reset(seed=0, options={"option": R.GRASP})
    for _ in range(200):
        _, r, term, trunc, info = env.step(np.array([0, 0, 1, 0, 0], np.float32))
        if term or trunc:
            break
    assert term and not trunc and info["harvest_success"] and r == 0.0 and env.trial_over


def test_scaling_and_high_level_state():
    raw = {"observation": np.ones(OBS_DIM, np.float32),
           "achieved_goal": np.ones(R.GOAL_DIM, np.float32),
           "desired_goal": np.ones(R.GOAL_DIM, np.float32)}
    s = scale_obs(raw)
    assert s["observation"][0] == 20.0 and s["observation"][-1] == 1.0  # ee offset, flag
    np.testing.assert_allclose(s["desired_goal"], GOAL_SCALE)
    h = high_level_obs(np.arange(OBS_DIM, dtype=np.float32))
    handled = OBS_LAYOUT["handled_minus_target"].start
    assert h.shape == (HIGH_OBS_DIM,) and handled not in h and handled + 3 not in h
    assert OBS_DIM - 1 not in h and OBS_LAYOUT["target_displacement"].start in h


# ---------------------------------------------------------------------------- PAES in SB3
def test_paes_ddpg_samples_through_its_schedule():
    from vgpa_cli.rl.sb3_adapter import batch, behaviour_action
    from vgpa_cli.methods.vgpa.build import build_agent
    from vgpa_cli.training.config import preset_config

    agent = build_agent(preset_config("smoke"))
    low = agent.low[R.PUSH]
    assert low.stage == R.PUSH and agent.low[R.GRASP].stage == R.GRASP
    obs = agent.env.begin_option(R.PUSH)
    low.num_timesteps = 0  # warm-up: uniform, SB3's branch
    a, buf = behaviour_action(low, obs, learning_starts=10)
    assert a.shape == (5,) and np.array_equal(a, buf[0])
    low.num_timesteps = 10
    # σ = 0 and α = γ = 0: the behaviour action is the deterministic actor's
    low.schedule = P.PaesSchedule([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [None, None])
    a, _ = behaviour_action(low, obs, learning_starts=10)
    np.testing.assert_allclose(a, low.actor_action(batch(obs)), atol=1e-6)
    # α = 1: uniform whatever the actor says
    low.schedule = P.PaesSchedule([1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [None, None])
    before = low.mode_counts[P.UNIFORM]
    behaviour_action(low, obs, learning_starts=10)
    assert low.mode_counts[P.UNIFORM] == before + 1
    # γ = 1 with a guide: the guide's action (σ = 0: no noise on it)
    low.schedule = P.PaesSchedule([0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [R.PUSH, R.PUSH])
    low.guide_actor = lambda o: np.full(5, 0.25, np.float32)
    a, _ = behaviour_action(low, obs, learning_starts=10)
    np.testing.assert_allclose(a, 0.25)
    # the `other` guide's observation asks for the other stage's goal and flag
    from vgpa_cli.policy.observation import OBS_LAYOUT as L

    g = P.as_stage(batch(obs), R.desired_goal(R.GRASP, agent.env.base.cfg.task), L["option"],
                   R.GRASP)
    assert g["desired_goal"][0, R.GRASP] == 1.0 and g["desired_goal"][0, R.PUSH] == 0.0
    assert math.isclose(float(g["observation"][0, -1]), 1.0)
    assert math.isclose(float(g["observation"][0, -2]), 0.0)


def test_paes_guides_best_other_and_none():
    """With one policy per option: `best` guides a stage by its own peak once that peak was
    mastered (S[g] = the peak), `other` by the highest mastered other stage, `none` never."""
    kw = dict(c_alpha=0.3, c_sigma=0.3, c_g=0.5, gamma_min=0.0, gamma_max=0.3, mastery=0.8)
    # push fell from a mastered 0.9 to 0.5; grasp is at 0.6 and never was mastered
    best = P.paes_schedule([0.5, 0.6], guide="best", best=[0.9, 0.6], **kw)
    assert best.guide == [R.PUSH, None] and best.best == [0.9, 0.6]
    assert best.gamma[0] == pytest.approx(0.2)  # 0.5·(0.9 − 0.5), inside [0, 0.3]
    assert best.gamma[1] == 0.0
    other = P.paes_schedule([0.5, 0.9], guide="other", **kw)
    assert other.guide == [R.GRASP, None] and other.gamma[0] == pytest.approx(0.2)
    none = P.paes_schedule([0.5, 0.9], guide="none", best=[0.95, 0.9], **kw)
    assert none.guide == [None, None] and none.gamma == [0.0, 0.0]
    with pytest.raises(ValueError):
        P.paes_schedule([0.0, 0.0], guide="teacher", **kw)


def test_controller_schedules_take_options_from_vision_or_grasp_only():
    """The diagnostic schedules: same low level, options from the vision-guided module (push
    while an obstacle is in the ROI) or grasp only; π^H is not asked."""
    from vgpa_cli.policy.controller import HierarchicalController

    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle(offset_x=0.004)])])
    still = lambda obs: np.zeros((1, 5), np.float32)  # noqa: E731 - a stub actor
    actors = {R.PUSH: still, R.GRASP: still}
    for schedule, first in (("vision", R.PUSH), ("grasp", R.GRASP)):
        c = HierarchicalController(high=None, actors=actors, caps={R.PUSH: 2, R.GRASP: 2},
                                   schedule=schedule)
        obs, _ = env.reset(seed=0)
        c.begin_trial(env)
        for _ in range(3):  # the push's cap of 2 ends it; the next option is chosen again
            obs, *_ = env.step(c.act(env, obs)[0])
        assert [o.option for o in c.options] == [first, first]
        assert all(o.source == schedule for o in c.options)
    with pytest.raises(ValueError, match="schedule"):
        HierarchicalController(high=None, actors=actors, caps={}, schedule="oracle")
    env.close()


def test_option_returns_by_hand_and_their_target():
    """`high_returns = "option"`: three steps of one option (r = −1 each, γ = 0.9) are
    stored with their returns to the option's end (−2.71, −1.9, −1) and discounts (0.729,
    0.81, 0.9), all bootstrapping from where the option ended; the target then adds
    discount·U there."""
    from vgpa_cli.methods.vgpa.episode import store_option_returns

    agent = DIOL(obs_dim=1, hidden=(4,), gamma=0.9, buffer_size=10)
    goal = np.array([0.0, 1.0])
    seg = [(np.array([float(t)]), -1.0, np.array([t + 1.0]), t == 2, False, None)
           for t in range(3)]
    store_option_returns(agent, goal, 0, seg, 0.9)
    b = agent.buffer
    np.testing.assert_allclose(b.reward[:3], [-1.0, -1.9, -2.71])
    np.testing.assert_allclose(b.discount[:3], [0.9, 0.81, 0.729])
    np.testing.assert_allclose(b.obs[:3, 0], [2.0, 1.0, 0.0])
    assert (b.next_obs[:3, 0] == 3.0).all() and b.ended[:3].all()
    # target of the first state: −2.71 + 0.729·max over options at the end (both nets −5, −2)
    q = np.array([[-5.0, -2.0]])
    y = diol_target(np.array([-2.71]), np.array([0.0]), np.array([1.0]), np.array([0]),
                    q, q, 0.9, np.array([0.729]))
    np.testing.assert_allclose(np.asarray(y), [-2.71 - 0.729 * 2.0], rtol=1e-6)
    # a one-step transition without a discount is the old target exactly
    agent.store(np.array([0.0]), goal, 1, -1.0, np.array([1.0]), ended=False, done=False)
    assert b.discount[3] == pytest.approx(0.9)


def test_initiation_sets_mask_acting_and_the_rechoice_target():
    """With options' initiation sets, an unavailable option is never chosen (greedy or
    ε-random) and the re-choice at an option's end maxes over the available ones only."""
    q1 = np.array([[-1.0, -5.0]])  # the push looks better at s′ ...
    y_all = diol_target(np.array([-1.0]), np.array([0.0]), np.array([1.0]), np.array([1]),
                        q1, q1, 0.9)
    y_masked = diol_target(np.array([-1.0]), np.array([0.0]), np.array([1.0]),
                           np.array([1]), q1, q1, 0.9, next_avail=np.array([[0.0, 1.0]]))
    np.testing.assert_allclose(np.asarray(y_all), [-1.9])       # −1 + 0.9·(−1)
    np.testing.assert_allclose(np.asarray(y_masked), [-5.5])    # ... but is closed: −1 + 0.9·(−5)
    agent = DIOL(obs_dim=2, hidden=(8,), seed=0)
    a, goal = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    rng = np.random.default_rng(0)
    assert {agent.act(a, goal, 1.0, rng, avail=[0.0, 1.0]) for _ in range(50)} == {1}
    assert agent.greedy(a, goal, avail=[0.0, 1.0]) == 1
    assert {agent.act(a, goal, 1.0, rng) for _ in range(50)} == {0, 1}


def test_available_options_read_the_observation():
    from vgpa_cli.config import TaskConfig
    from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT, available_options

    o = np.zeros(OBS_DIM, np.float32)
    base = OBS_LAYOUT["obstacles_minus_target"].start
    assert list(available_options(o, TaskConfig())) == [0.0, 1.0]   # nothing to push
    o[base:base + 4] = [0.030, 0.0, -0.03, 1.0]                    # 30 mm off, beneath
    assert list(available_options(o, TaskConfig())) == [1.0, 1.0]  # band: in the ROI
    chain = TaskConfig(push_goal="chain")
    assert list(available_options(o, chain)) == [0.0, 1.0]         # chain: the wall deflects it
    # the paper's choice (push_initiation = "roi"): any obstacle in the ROI opens the push
    assert list(available_options(o, chain, "roi")) == [1.0, 1.0]
    o[base:base + 4] = [0.045, 0.0, -0.03, 1.0]                    # outside the ROI's 40 mm
    assert list(available_options(o, chain, "roi")) == [0.0, 1.0]
    o[base:base + 4] = [0.010, 0.005, -0.03, 1.0]
    assert list(available_options(o, chain)) == [1.0, 1.0]


def test_a_push_with_nothing_in_the_way_handles_the_nearest_roi_obstacle():
    """Under `chain` a push π^H chose with no obstacle in the grasp's way (the ROI initiation
    set) moves the ROI obstacle nearest the axis; with one in the way, that one."""
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.envs import rewards as R
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
    from vgpa_cli.policy.observation import OBS_LAYOUT
    from vgpa_cli.envs.observers import GroundTruth
    from vgpa_cli.perception.roi import lateral_distance
    from vgpa_cli.scenarios.io import load_suite

    scenes = [s for s in load_suite("scenarios/train") if s.level == "slight"]
    env = StrawberryHarvestEnv(scenarios=scenes, observer=GroundTruth(),
                               world_config=WorldConfig.from_dict({"task": {"push_goal": "chain"}}))
    seen = set()
    try:
        for s in scenes:
            env.reset(seed=0, options={"scenario": s})
            p = env.perceived
            d = lateral_distance(p.target, p.obstacles[0])
            kind = "way" if d < env.cfg.task.chain_clear else "roi"
            env.set_option(R.PUSH)
            o = env._obs()["observation"]
            assert o[OBS_LAYOUT["handled_present"]][0] == 1.0, (s.id, kind)
            seen.add(kind)
            if seen == {"way", "roi"}:
                break
    finally:
        env.close()
    assert seen == {"way", "roi"}


def test_the_greedy_hierarchy_keeps_to_the_initiation_sets():
    """`HierarchicalController(initiation_sets=True)` (what `vgpa eval --run` loads for such
    a run) never chooses the push with nothing in the grasp's way, even where Q says push."""
    from types import SimpleNamespace

    from vgpa_cli.policy.controller import HierarchicalController
    from vgpa_cli.policy.observation import HIGH_OBS_DIM
    from vgpa_cli.config import TaskConfig
    from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT

    high = DIOL(obs_dim=HIGH_OBS_DIM, hidden=(8,), seed=0)
    with th.no_grad():  # Q(push) = 0 > Q(grasp) = −10 everywhere
        for q in (high.q1, high.q2):
            last = [m for m in q.modules() if isinstance(m, th.nn.Linear)][-1]
            last.weight.zero_()
            last.bias.copy_(th.tensor([0.0, -10.0]))
    env = SimpleNamespace(cfg=SimpleNamespace(task=TaskConfig(push_goal="chain")))
    obs = {"observation": np.zeros(OBS_DIM, np.float32),
           "achieved_goal": np.zeros(R.GOAL_DIM, np.float32),
           "desired_goal": np.zeros(R.GOAL_DIM, np.float32)}
    free = HierarchicalController(high=high, actors={}, caps={})
    masked = HierarchicalController(high=high, actors={}, caps={}, initiation_sets=True)
    assert free.choose(env, obs) == 0 and masked.choose(env, obs) == 1
    base = OBS_LAYOUT["obstacles_minus_target"].start
    obs["observation"][base:base + 4] = [0.010, 0.0, -0.03, 1.0]  # one in the grasp's way
    assert masked.choose(env, obs) == 0
