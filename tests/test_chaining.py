"""Skill chaining (issue 20): the initiation-set test on hand-worked states, `band` bit for bit,
the chain reward through the goal vector, and the demonstrations' split guard."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from vgpa_cli.teachers.scripted import DIRECT_PLAN, TUNED_PUSH_PLAN, PlanController
from vgpa_cli.config import ConfigError, TaskConfig, WorldConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.chaining import initiation_test, push_frame
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.perception.roi import obstacles_in_way, vision_guided_option
from vgpa_cli.scenarios.io import load_suite

TASK = dataclasses.replace(TaskConfig(), push_goal="chain", chain_offset=(0.042, 0.062),
                           chain_along=(0.008, 0.016), chain_across=0.004, chain_clear=0.024)
mm = 0.001


def test_push_frame_by_hand():
    # obstacle 50 mm along +x; cup 12 mm towards it and 3 mm to its left (+y)
    assert push_frame((0.050, 0.0, -0.02), (0.012, 0.003, -0.04)) == pytest.approx(
        (0.050, 0.012, 0.003))
    # the same scene turned by 90°: obstacle along +y; +x is then "right" (across < 0)
    off, along, across = push_frame((0.0, 0.050, -0.02), (0.003, 0.012, -0.04))
    assert (off, along, across) == pytest.approx((0.050, 0.012, -0.003))
    # 3-4-5: obstacle at (30, 40) mm is 50 mm out; the cup at (6, 8) mm is 10 mm along it
    assert push_frame((0.030, 0.040, 0.0), (0.006, 0.008, 0.0)) == pytest.approx(
        (0.050, 0.010, 0.0))


def _test(handled, ee, disp=(0, 0, 0), others=()):
    return initiation_test(np.array(handled), np.array(ee), np.array(disp),
                           [np.array(o) for o in others], TASK)


def test_initiation_set_inside_outside_and_edges():
    h, c = (0.050, 0.0, -0.02), (0.012, 0.0, -0.045)
    assert _test(h, c)                                           # the tuned hand-over
    assert not initiation_test(None, np.array(c), np.zeros(3), [], TASK)  # nothing pushed
    # offset: 42 and 62 mm are inside (inclusive), 41.9 and 62.1 outside
    assert _test((42 * mm, 0, -0.02), c) and _test((62 * mm, 0, -0.02), c)
    assert not _test((41.9 * mm, 0, -0.02), c) and not _test((62.1 * mm, 0, -0.02), c)
    # along: 8 and 16 mm inside, 7.9 and 16.1 outside
    assert _test(h, (8 * mm, 0, -0.045)) and _test(h, (16 * mm, 0, -0.045))
    assert not _test(h, (7.9 * mm, 0, -0.045)) and not _test(h, (16.1 * mm, 0, -0.045))
    # across: ±4 mm inside, ±4.1 outside
    assert _test(h, (0.012, 4 * mm, -0.045)) and _test(h, (0.012, -4 * mm, -0.045))
    assert not _test(h, (0.012, 4.1 * mm, -0.045)) and not _test(h, (0.012, -4.1 * mm, -0.045))
    # the target knocked: 10 mm is still in place, 10.1 mm is not
    assert _test(h, c, disp=(0.010, 0, 0)) and not _test(h, c, disp=(0.0101, 0, 0))
    # another obstacle in the way: nearer the axis than 24 mm in the ROI's height band
    assert not _test(h, c, others=[(0.0239, 0, -0.03)])
    assert _test(h, c, others=[(0.024, 0, -0.03)])               # the wall deflects it
    assert _test(h, c, others=[(0.010, 0, -0.121)])               # below the ROI
    assert _test(h, c, others=[(0.010, 0, 0.016)])                # above it


def test_obstacles_in_way_band_is_the_roi_chain_the_near_axis():
    t = np.zeros(3)
    obstacles = [np.array([0.030, 0.0, -0.03]), np.array([0.010, 0.005, -0.03])]
    band = TaskConfig()
    assert obstacles_in_way(t, obstacles, band) == [1, 0]          # every ROI obstacle
    assert obstacles_in_way(t, obstacles, TASK) == [1]             # only the near-axis one
    assert vision_guided_option(t, obstacles[:1], band) == R.PUSH
    assert vision_guided_option(t, obstacles[:1], TASK) == R.GRASP  # 30 mm: deflected


def test_chain_reward_from_the_goal_vector_and_her_relabelling():
    want = R.desired_goal(R.PUSH, TASK)
    assert want[R.I_OFFSET] == pytest.approx(0.052) and want[3] == pytest.approx(0.012)
    got = R.achieved_goal(R.PUSH, 0.050, np.zeros(3), 0.0, (0, 0, 0), (0.012, 0.001))
    assert R.compute_reward(got, want, TASK) == 0.0
    far = R.achieved_goal(R.PUSH, 0.030, np.zeros(3), 0.0, (0, 0, 0), (0.012, 0.001))
    assert R.compute_reward(far, want, TASK) == pytest.approx(-0.7)
    # HER: a relabelled goal (another achieved point) is judged by the same box around it
    assert R.compute_reward(far, far, TASK) == 0.0
    assert R.compute_reward(got, far, TASK) == pytest.approx(-0.7)
    # batched path equals the scalar one
    a = np.stack([got, far, got])
    d = np.stack([want, want, far])
    assert np.array_equal(R.compute_reward(a, d, TASK),
                          [R.compute_reward(x, y, TASK) for x, y in zip(a, d)])
    # no obstacle handled: never reached
    none = R.achieved_goal(R.PUSH, R.NO_OBSTACLE, np.zeros(3), 0.0)
    assert R.compute_reward(none, want, TASK) == pytest.approx(-0.7)


def test_bad_push_goal_is_one_config_error():
    with pytest.raises(ConfigError, match="push_goal"):
        WorldConfig.from_dict({"task": {"push_goal": "ring"}})
    with pytest.raises(ConfigError, match="chain_offset"):
        WorldConfig.from_dict({"task": {"chain_offset": [0.05, 0.04]}})


GOLDEN = Path(__file__).parent / "data" / "band_golden.npz"


def test_band_reproduces_the_rewards_and_terminations_bit_for_bit():
    """The golden file was recorded by commit 4cb3b5f (before `push_goal` existed):
    tuned-push and direct trials on six training scenes, every step's reward, flags, goals
    and observation. `band` must give them back exactly."""
    gold = np.load(GOLDEN)
    suite = load_suite("scenarios/train")
    ids = ("train-slight-000", "train-slight-003", "train-moderate-001", "train-moderate-014",
           "train-dense-002", "train-dense-027")
    rows = {k: [] for k in gold.files}
    for plan in (TUNED_PUSH_PLAN, DIRECT_PLAN):
        for s in [s for s in suite if s.id in ids]:
            env = StrawberryHarvestEnv(scenarios=suite)
            obs, _ = env.reset(seed=trial_seed(s, 0), options={"scenario": s})
            c = PlanController(plan)
            c.begin_trial(env)
            while True:
                obs, r, te, tr, info = env.step(c.act(env, obs))
                for k, v in (("reward", r), ("terminated", te), ("truncated", tr),
                             ("is_success", info["is_success"]),
                             ("perceived_success", info["perceived_success"]),
                             ("achieved_goal", obs["achieved_goal"]),
                             ("desired_goal", obs["desired_goal"]),
                             ("perceived_achieved", env.perceived_achieved()),
                             ("option", env.option), ("observation", obs["observation"])):
                    rows[k].append(v)
                if te or tr:
                    break
            env.close()
    for k in gold.files:
        assert np.array_equal(np.asarray(rows[k]), gold[k]), k
    # the file exercises what matters: pushes that reached Eq. 8's band, and harvests
    push = gold["option"] == R.PUSH
    assert gold["is_success"][push].any() and gold["terminated"].any()


def test_chain_push_ends_in_the_grasps_initiation_set():
    """Under `chain` the env's perceived sub-goal is the box: a push that reached it as
    perceived (state observer) is in the initiation set in the true world."""
    world = WorldConfig.from_dict({"task": {"push_goal": "chain"}})
    suite = load_suite("scenarios/train")
    env = StrawberryHarvestEnv(scenarios=suite, world_config=world)
    from vgpa_cli.teachers.experts import PushExpert

    expert = PushExpert(world)
    reached = 0
    for s in suite[:40]:
        obs, _ = env.reset(seed=trial_seed(s, 0), options={"scenario": s})
        if env.vision_guided_option() != R.PUSH:
            continue
        env.set_option(R.PUSH)

        obs = env.current_observation()
        for _ in range(60):
            obs, r, te, tr, info = env.step(expert(obs["observation"]))
            if env.perceived_reached() or te or tr:
                break
        if env.perceived_reached():
            reached += 1
            assert info["is_success"] and r == 0.0
            assert env.in_initiation_set() or env.vision_guided_option() == R.PUSH
    env.close()
    assert reached >= 5


def test_table1_names_a_chain_world_by_its_push_goal():
    from vgpa_cli.reports.table1 import world_label

    assert world_label({}) == "default"
    assert world_label({"task": {"push_goal": "chain"}}) == "push_goal=chain"
    other = world_label({"task": {"push_goal": "chain", "stay_put": 0.02}})
    assert other not in ("default", "push_goal=chain") and len(other) == 8


def test_expert_labels_never_come_from_the_test_split():
    from vgpa_cli.methods.imitation.bc import LabelSet
    from vgpa_cli.methods.imitation.dagger import push_rollout

    test = load_suite("scenarios/test")[:2]
    env = StrawberryHarvestEnv(scenarios=test, world_config=WorldConfig.from_dict(
        {"task": {"push_goal": "chain"}}))
    labels = LabelSet()
    rollout = push_rollout(env, env.cfg, test, trials=2, rng=np.random.default_rng(0))
    with pytest.raises(Exception, match="never sees the test split"):
        rollout(None, 1.0, labels)
    env.close()


def test_behaviour_cloning_fits_the_expert_and_dagger_is_deterministic():
    """Behaviour cloning on one scene's expert pushes cuts the actor's error against the
    expert several-fold; two DAgger iterations with one seed give the same labels and the
    same weights twice."""
    import torch as th
    from stable_baselines3.common.vec_env import DummyVecEnv

    from vgpa_cli.methods.imitation.bc import LabelSet, actor_fn, bc_fit
    from vgpa_cli.envs.options import OptionEnv
    from vgpa_cli.methods.vgpa.build import build_low, schedule_for
    from vgpa_cli.training.config import preset_config
    from vgpa_cli.methods.imitation.dagger import dagger, push_rollout

    world = WorldConfig.from_dict({"task": {"push_goal": "chain"}})
    scenes = [s for s in load_suite("scenarios/train") if s.id == "train-moderate-014"]
    cfg = preset_config('smoke', low={"net": [64, 64]})
    keys = ("observation", "achieved_goal", "desired_goal")

    def model_and_env():
        env = StrawberryHarvestEnv(scenarios=scenes, world_config=world)
        th.manual_seed(0)
        return build_low(cfg, DummyVecEnv([lambda: OptionEnv(env)]), R.PUSH,
                         schedule_for(cfg, [0.0, 0.0])), env

    model, env = model_and_env()
    labels = LabelSet()
    push_rollout(env, world, scenes, 2, np.random.default_rng(0))(None, 1.0, labels)
    data = labels.arrays()

    def error():
        act = actor_fn(model)
        return float(np.mean([np.abs(act({k: data[f"obs.{k}"][i:i + 1] for k in keys})
                                     - data["actions"][i]).mean() for i in range(len(labels))]))

    before = error()
    bc_fit(model, labels, epochs=1500, batch_size=64, rng=np.random.default_rng(0), cosine=True)
    assert len(labels) > 20 and error() < 0.3 * before
    env.close()

    def run():
        model, env = model_and_env()
        rng = np.random.default_rng(3)
        labels = dagger(model, push_rollout(env, world, scenes, 1, rng), epochs=2,
                        batch_size=64, rng=rng, iterations=2)
        env.close()
        return model, labels

    (m1, l1), (m2, l2) = run(), run()
    assert np.array_equal(l1.arrays()["actions"], l2.arrays()["actions"])
    assert np.array_equal(l1.arrays()["taken"], l2.arrays()["taken"])
    for a, b in zip(m1.actor.parameters(), m2.actor.parameters()):
        assert th.equal(a, b)


def test_dagger_draws_dense_scenes_by_their_weight():
    """`start.imitation.dense_weight`: at 1 the trials are drawn exactly as before (scene
    index, then reset seed, from one generator); at w a dense scene is w times as likely as
    another; a weight ≤ 0 is a one-line config error."""
    from types import SimpleNamespace as NS

    import numpy as np

    from vgpa_cli.errors import ConfigError
    from vgpa_cli.methods.imitation.dagger import draw_trials
    from vgpa_cli.training.checks import check_config
    from vgpa_cli.training.config import preset_config

    scenes = [NS(level="slight"), NS(level="moderate"), NS(level="dense")]
    old = np.random.default_rng(4)
    expected = [(scenes[int(old.integers(3))], int(old.integers(2**31 - 1))) for _ in range(50)]
    assert draw_trials(np.random.default_rng(4), scenes, 50) == expected
    drawn = draw_trials(np.random.default_rng(4), scenes, 6000, dense_weight=4.0)
    share = sum(s.level == "dense" for s, _ in drawn) / len(drawn)
    assert abs(share - 4 / 6) < 0.02
    assert drawn == draw_trials(np.random.default_rng(4), scenes, 6000, dense_weight=4.0)
    with pytest.raises(ConfigError, match="dense_weight must be > 0"):
        check_config(preset_config("default").replace(start={"imitation": {"dense_weight": 0.0}}))
