"""`vgpa/StrawberryHarvest-v0`: the env contract, rewards (Eqs. 7–10) and the option hooks."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vgpa_cli  # noqa: F401
from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.config import TaskConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT

TASK = TaskConfig()


def test_registered_and_passes_both_checkers():
    env = gym.make("vgpa/StrawberryHarvest-v0")
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert obs["observation"].shape == (OBS_DIM,)
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (R.GOAL_DIM,)
    env.close()


def test_push_reward_eq8_band():
    # hand-worked: 39 mm out, 40 in, 42.5 in, 45 in, 46 out; the sign does not matter
    got = R.push_reward([0.039, 0.040, 0.0425, 0.045, 0.046, -0.042])
    assert got.tolist() == [-1, 0, 0, 0, -1, 0]


def test_grasp_reward_eq9():
    got = R.grasp_reward([[0.006, 0.008, 0.0], [0.006, 0.0081, 0.0], [0, 0, 0]])
    assert got.tolist() == [0, -1, 0]  # 10.0 mm in, 10.08 mm out


def test_pose_reward_eq10():
    got = R.pose_reward([math.radians(9.9), math.radians(-10.0), math.radians(10.5)])
    assert got.tolist() == [0, 0, -1]


def test_low_level_reward_weights():
    assert R.low_level_reward(0, 0) == 0.0
    assert R.low_level_reward(-1, 0) == pytest.approx(-0.7)
    assert R.low_level_reward(0, -1) == pytest.approx(-0.3)
    assert R.low_level_reward(-1, -1) == pytest.approx(-1.0)


def test_high_level_reward_eq7():
    assert R.high_level_reward([0, 1], [0, 1]) == 0.0
    assert R.high_level_reward([0, 1], [1, 0]) == -1.0
    assert R.high_level_reward([1, 0], [0, 0]) == -1.0
    assert R.high_level_achieved(separated=True, harvested=False).tolist() == [1, 0]
    assert R.high_level_achieved(separated=True, harvested=True).tolist() == [0, 1]
    assert R.high_level_achieved(separated=False, harvested=False).tolist() == [0, 0]


def test_compute_reward_from_goal_vectors_batched():
    push = R.desired_goal(R.PUSH, TASK)
    grasp = R.desired_goal(R.GRASP, TASK)
    achieved = np.stack([
        R.achieved_goal(R.PUSH, 0.041, [0.1, 0, 0], 0.0),                # in band, upright: 0
        R.achieved_goal(R.PUSH, 0.030, [0, 0, 0], 0.0),                  # short: −0.7
        R.achieved_goal(R.GRASP, 0.0, [0.005, 0, 0.005], math.radians(12)),  # close, tilted
        R.achieved_goal(R.GRASP, 0.0, [0.02, 0, 0], math.radians(30)),   # both wrong: −1
        # the target knocked 15 mm off where it hung: a side approach's "capture" is a miss
        R.achieved_goal(R.GRASP, 0.0, [0.004, 0, 0], 0.0, [0.012, 0.009, 0.0]),  # −0.7
        R.achieved_goal(R.GRASP, 0.0, [0.004, 0, 0], 0.0, [0.006, 0.0079, 0.0]),  # 9.9 mm: 0
        R.achieved_goal(R.PUSH, 0.042, [0, 0, 0], 0.0, [0.0, 0.0, 0.011]),  # target lifted
        R.achieved_goal(R.PUSH, R.NO_OBSTACLE, [0, 0, 0], 0.0),           # nothing pushed
    ])
    desired = np.stack([push, push, grasp, grasp, grasp, grasp, push, push])
    got = R.compute_reward(achieved, desired, TASK)
    np.testing.assert_allclose(got, [0.0, -0.7, -0.3, -1.0, -0.7, 0.0, -0.7, -0.7])
    # HER relabelling: a desired goal taken from an achieved one always scores its distance
    relabelled = R.compute_reward(achieved, achieved, TASK)
    np.testing.assert_allclose(relabelled, [0.0, 0.0, -0.3, -0.3, 0.0, 0.0, 0.0, 0.0])
    # unused fields stay 0: a push goal carries no ee offset, a grasp goal no push offset
    assert achieved[0][R.I_DELTA].tolist() == [0, 0, 0] and achieved[2][R.I_OFFSET] == 0
    env = StrawberryHarvestEnv(scenarios=[make_scenario()])
    np.testing.assert_allclose(env.compute_reward(achieved, desired, [{}] * 8), got)


def test_single_goal_reward_equals_the_batched_path():
    rng = np.random.default_rng(0)
    n = 400
    achieved = np.zeros((n, R.GOAL_DIM))
    desired = np.zeros((n, R.GOAL_DIM))
    opts = rng.integers(0, 2, n)
    achieved[np.arange(n), opts] = desired[np.arange(n), opts] = 1.0
    achieved[:, 2] = rng.uniform(0.03, 0.05, n)
    desired[:, 2] = np.where(opts == 0, 0.0425, 0.0)
    achieved[:, 3:6] = rng.normal(0, 0.008, (n, 3))
    achieved[:, 6] = rng.uniform(-0.3, 0.3, n)
    achieved[:, 7:10] = rng.normal(0, 0.006, (n, 3))
    batched = R.compute_reward(achieved, desired, TASK)
    single = [R.compute_reward(a, d, TASK) for a, d in zip(achieved, desired)]
    np.testing.assert_allclose(single, batched)
    assert len(set(np.round(batched, 2))) == 4  # all four reward values occur


def test_grasp_straight_up_is_a_terminated_success():
    env = StrawberryHarvestEnv(scenarios=[make_scenario()])
    env.reset(seed=0)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(np.array([0, 0, 1, 0, 0], dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc and info["harvest_success"] and info["is_success"] and r == 0.0
    assert info["failure_reason"] is None


def test_timeout_is_truncation():
    env = StrawberryHarvestEnv(scenarios=[make_scenario()], max_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        *_, term, trunc, info = env.step(np.zeros(5, dtype=np.float32))
    assert trunc and not term and info["failure_reason"] == "timeout"


def test_option_switch_keeps_the_world_and_targets_the_roi_obstacle():
    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle(offset_x=0.004)])])
    obs, info = env.reset(seed=0, options={"option": "push"})
    assert env.vision_guided_option() == R.PUSH and not info["separated"]
    present = OBS_LAYOUT["handled_present"].start
    assert obs["desired_goal"][R.PUSH] == 1 and obs["observation"][present] == 1.0
    assert obs["achieved_goal"][R.I_OFFSET] == pytest.approx(0.004, abs=1e-4)
    for _ in range(4):
        env.step(np.array([0, 0, 1, 0, 0], dtype=np.float32))
    ee_before = env.world_state.ee.copy()
    env.set_option("grasp")
    assert np.array_equal(env.world_state.ee, ee_before)
    obs = env._obs()
    assert obs["desired_goal"][R.GRASP] == 1 and obs["observation"][present] == 0.0


def test_a_push_with_nothing_to_push_is_no_push():
    env = StrawberryHarvestEnv(scenarios=[make_scenario()])  # no obstacle at all
    obs, _ = env.reset(seed=0, options={"option": "push"})
    assert obs["achieved_goal"][R.I_OFFSET] == R.NO_OBSTACLE
    for _ in range(5):
        obs, r, term, trunc, info = env.step(np.zeros(5, dtype=np.float32))
        assert r < 0 and not info["is_success"] and not info["perceived_success"]
    assert env.perceived_achieved()[R.I_OFFSET] == R.NO_OBSTACLE


def test_perceived_goal_is_the_true_one_under_ground_truth_and_tracks_the_push():
    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle(offset_x=0.004)])])
    obs, _ = env.reset(seed=0, options={"option": "push"})
    for _ in range(6):
        obs, *_ = env.step(np.array([0.3, 0, 0.5, 0, 0], dtype=np.float32))
        np.testing.assert_allclose(env.perceived_achieved(), obs["achieved_goal"], atol=1e-6)
    # the observation's pushed obstacle is where perception tracked it
    handled = obs["observation"][OBS_LAYOUT["handled_minus_target"]]
    true = env.world_state.obstacles[0].position - env.world_state.target.position
    np.testing.assert_allclose(handled, true, atol=1e-6)


def test_a_recorded_world_restores_exactly_at_a_later_reset():
    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle(offset_x=0.004)])])
    env.reset(seed=3)
    for _ in range(6):
        env.step(np.array([0.3, 0.1, 0.5, 0, 0], dtype=np.float32))
    snap = env.snapshot()
    actions = [np.random.default_rng(k).uniform(-0.3, 0.3, 5) for k in range(15)]
    first = [env.step(a)[0]["observation"].copy() for a in actions]
    env.reset(seed=9)  # another trial in between
    env.reset(options={"scenario": env.scenarios[0], "snapshot": snap})
    assert env.world.step_count == 6
    again = [env.step(a)[0]["observation"].copy() for a in actions]
    assert all(np.array_equal(x, y) for x, y in zip(first, again))
    # a second snapshot of another world restores as itself (PyBullet caches restored files
    # by name: a reused name would bring back the first one)
    env.reset(seed=4)
    env.step(np.array([0, 0, 1, 0, 0], dtype=np.float32))
    other = env.snapshot()
    env.reset(options={"scenario": env.scenarios[0], "snapshot": other})
    assert env.world.step_count == 1


def test_auto_option_follows_the_ground_truth_roi():
    env = StrawberryHarvestEnv(scenarios=[make_scenario()])
    _, info = env.reset(seed=0, options={"option": "auto"})
    assert info["option"] == R.GRASP and info["separated"]


def test_unknown_scenario_and_option_are_user_errors():
    from vgpa_cli.errors import VgpaError

    env = StrawberryHarvestEnv(scenarios=[make_scenario()])
    with pytest.raises(VgpaError):
        env.reset(options={"scenario": "no-such-id"})
    with pytest.raises(VgpaError):
        env.reset(options={"option": "pull"})


def test_start_jitter_varies_trials_but_not_seeds():
    env = StrawberryHarvestEnv(scenarios=[make_scenario()])
    starts = []
    for seed in (1, 1, 2):
        env.reset(seed=seed)
        starts.append(env.world_state.ee.copy())
    np.testing.assert_array_equal(starts[0], starts[1])
    offset = starts[2] - starts[0]
    assert np.linalg.norm(offset) > 1e-4
    base = np.array(make_scenario().gripper_start.position)
    assert np.all(np.abs(starts[2] - base) <= TASK.start_jitter + 1e-3)


@pytest.mark.parametrize("mode", ["lateral", "x"])
def test_push_offset_is_what_eq8_measures(mode):
    """An obstacle hanging 12 mm along x and 16 mm along y from the target's axis: the push's
    achieved offset is their hypotenuse, 20 mm ('lateral'), or 12 mm ('x', the paper's
    literal (obs-to-tar)_x)."""
    ob = dataclasses.replace(beneath_obstacle(), attach=(0.012, 0.016, 1.0))
    env = StrawberryHarvestEnv(scenarios=[make_scenario([ob])],
                               world_config={"task": {"push_offset": mode}})
    env.reset(seed=0, options={"option": "push"})
    s = env.world_state
    d = np.asarray(s.obstacles[0].position) - np.asarray(s.target.position)
    want = math.hypot(d[0], d[1]) if mode == "lateral" else abs(d[0])
    ag = env._obs()["achieved_goal"]
    assert ag[R.I_OFFSET] == pytest.approx(want, abs=1e-6)
    assert ag[R.I_OFFSET] == pytest.approx(0.020 if mode == "lateral" else 0.012, abs=0.002)
    env.close()


def test_bad_push_offset_is_a_config_error():
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.errors import ConfigError
    with pytest.raises(ConfigError, match="push_offset"):
        WorldConfig.from_dict({"task": {"push_offset": "y"}})
