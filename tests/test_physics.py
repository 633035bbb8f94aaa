"""Physics invariants of the world (issue: simulation core)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.sim.world import World


@pytest.fixture()
def world():
    w = World()
    yield w
    w.close()


def test_fruit_left_alone_drifts_less_than_1mm_in_5s(world, suites):
    for scenario in (make_scenario(), suites["test"][45]):  # a hand-built and a dense cluster
        s0 = world.load(scenario)
        s1 = world.settle(5.0)
        for a, b in zip(s0.fruits, s1.fruits):
            assert np.linalg.norm(b.position - a.position) < 1e-3


def test_pushed_fruit_swings_back_within_5mm_in_3s(world):
    s = world.load(make_scenario(start=(-0.06, 0.0, 0.92)))
    rest = s.target.position.copy()
    for _ in range(60):  # push sideways with the cup wall until 40 mm off rest in x
        s = world.step([0.5, 0, 0, 0, 0])
        if s.target.position[0] - rest[0] >= 0.040:
            break
    assert s.target.position[0] - rest[0] >= 0.040, "the cup did not push the fruit 40 mm"
    assert world.monitor.max_contact, "the push must come through contact"
    for _ in range(8):  # withdraw down and away
        s = world.step([-1, 0, -1, 0, 0])
    t0 = s.sim_time
    while s.sim_time - t0 < 3.0:
        s = world.step([0, 0, 0, 0, 0])
    assert np.linalg.norm(s.target.position - rest) < 5e-3


def test_straight_up_under_exposed_target_succeeds(world):
    world.load(make_scenario())
    for _ in range(200):
        out = world.outcome(world.step([0, 0, 1, 0, 0]))
        if out.done:
            break
    assert out.success and out.reason is None


def test_straight_up_under_obstacle_beneath_swallows_it(world):
    world.load(make_scenario([beneath_obstacle()]))
    for _ in range(200):
        out = world.outcome(world.step([0, 0, 1, 0, 0]))
        if out.done:
            break
    assert not out.success and out.reason == "swallowed_obstacle"


def test_cup_pressing_a_fruit_into_the_gutter_is_damage(world):
    world.load(make_scenario(target_length=0.06))
    for _ in range(200):
        out = world.outcome(world.step([0, 0, 1, 0, 0.0]))
        if out.done:
            break
    # capture happens on the way up; pressing on past it is what damage guards against
    assert out.success
    w2 = World()
    try:
        # the rim under the fruit's centre lifts it (the stem buckles) until the gutter stops
        # it: from there on the fruit is crushed between rim and gutter
        w2.load(make_scenario(start=(0.027, 0.0, 0.85), target_length=0.06))
        for _ in range(60):
            out = w2.outcome(w2.step([0, 0, 1, 0, 0]))
            if out.done:
                break
        assert out.reason in {"damage", "dropped_target"}
    finally:
        w2.close()


def test_random_actions_everywhere_stay_physical(suites):
    """200 random-action episodes over all 160 scenarios: no NaN, nothing leaves a 1 m box,
    no fruit comes off its stem unless the trial records `dropped_target`."""
    rng = np.random.default_rng(0)
    scenarios = suites["train"] + suites["test"]
    w = World()
    reasons = []
    try:
        for ep in range(200):
            sc = scenarios[ep % len(scenarios)]
            s = w.load(sc)
            centre = np.asarray(sc.target.rest_position)
            for _ in range(w.cfg.task.max_steps):
                s = w.step(rng.uniform(-1, 1, 5))
                out = w.outcome(s)
                positions = [s.ee] + [f.position for f in s.fruits]
                assert all(np.all(np.isfinite(p)) for p in positions)
                assert all(np.max(np.abs(p - centre)) <= 0.5 for p in positions)
                if out.reason != "dropped_target":
                    for spec, f in zip(sc.fruits, s.fruits):
                        stem = np.linalg.norm(np.asarray(spec.attach) - f.position)
                        # a stem may buckle (shorten) under a push, never stretch
                        assert stem - spec.peduncle_length < 5e-3  # the buckling joint's limit is soft under a yank
                if out.done:
                    break
            reasons.append(out.reason)
    finally:
        w.close()
    assert "unstable" not in reasons


def test_same_seed_same_actions_same_observations():
    import gymnasium as gym

    import vgpa_cli.envs  # noqa: F401 - registers the env

    runs = []
    for _ in range(2):
        env = gym.make("vgpa/StrawberryHarvest-v0")
        obs, _ = env.reset(seed=7)
        rng = np.random.default_rng(3)
        trace = [obs["observation"].copy()]
        for _ in range(60):
            obs, *_ = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
            trace.append(obs["observation"].copy())
        env.close()
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_save_restore_gives_identical_futures(suites):
    w = World()
    try:
        w.load(suites["test"][30])
        for _ in range(5):
            w.step([0.2, 0, 0.8, 0, 0])
        snap = w.save()
        actions = np.random.default_rng(1).uniform(-1, 1, (30, 5))
        a = [w.step(x).ee.copy() for x in actions]
        w.restore(snap)
        b = [w.step(x).ee.copy() for x in actions]
        np.testing.assert_allclose(a, b, atol=1e-9)
    finally:
        w.close()
