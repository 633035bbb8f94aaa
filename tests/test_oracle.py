"""The privileged oracle, certified suites, the tuned scripted push and demonstrations
(issue 12)."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import vgpa_cli.sim.world as world_module
from vgpa_cli.teachers.oracle import Oracle, plan_family
from tests.conftest import copy_scenes
from vgpa_cli.teachers.baselines import make_baseline
from vgpa_cli.teachers.scripted import TUNED_PUSH_PLAN, PlanController, PushPlan
from vgpa_cli.cli.app import app
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.certify import Certifier
from vgpa_cli.evaluation.protocol import run_trial
from vgpa_cli.evaluation.tuning import push_grid, tune_push_plan
from vgpa_cli.scenarios.generator import generate_suite
from vgpa_cli.scenarios.io import dumps, load_scenario, load_suite

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1] / "scenarios"
THREE = ["test-slight-001", "test-moderate-002", "test-dense-003"]


@pytest.fixture()
def suite3(tmp_path):
    return copy_scenes(tmp_path / "s3", THREE, certified=False)  # as a user's own scenes


def test_certify_three_scenes_end_to_end(suite3):
    res = runner.invoke(app, ["scenarios", "certify", str(suite3), "--trials", "2"])
    assert res.exit_code == 0, res.output
    env = StrawberryHarvestEnv(scenarios=load_suite(suite3))
    oracle = Oracle()
    try:
        for sid in THREE:
            s = load_scenario(suite3 / f"{sid}.json")  # the file validates with its certificate
            trials = s.certificate["trials"]
            assert [t["trial"] for t in trials] == [0, 1]
            for t in trials:
                assert t["rollouts"] >= 1 and (t["plan"] is not None) == t["solved"]
                # the certificate is the trial: the oracle's evaluation reproduces it
                r = run_trial(env, oracle, s, t["trial"])
                assert bool(r.success) == t["solved"]
                assert oracle.result.rollouts == t["rollouts"]
                assert oracle.result.plan.to_dict() == t["plan"]
    finally:
        env.close()
        oracle.close()
    listed = runner.invoke(app, ["scenarios", "list", str(suite3)])
    assert listed.exit_code == 0 and "2/2" in listed.output and "certified" in listed.output


def test_oracle_touches_the_world_only_through_step_and_reset(monkeypatch):
    """Every PyBullet call that changes a world must come from inside `World.load` (a reset) or
    `World.step`, in the real trial and in the oracle's copy alike; saving and restoring
    states is never used."""
    depth = {"n": 0}
    mutating = ("reset", "restore", "save", "change", "apply", "set", "create", "remove",
                "step", "load")
    illegal: list[str] = []

    class Guarded:
        def __init__(self, client):
            self._c = client

        def __getattr__(self, name):
            attr = getattr(self._c, name)
            if callable(attr) and name.startswith(mutating):
                def call(*a, **k):
                    if depth["n"] == 0:
                        illegal.append(name)
                    return attr(*a, **k)
                return call
            return attr

    def inside(fn):
        def wrapped(self, *a, **k):
            depth["n"] += 1
            try:
                return fn(self, *a, **k)
            finally:
                depth["n"] -= 1
        return wrapped

    real_make = world_module.make_client
    monkeypatch.setattr(world_module, "make_client", lambda cfg: Guarded(real_make(cfg)))
    for name in ("load", "step"):
        monkeypatch.setattr(world_module.World, name, inside(getattr(world_module.World, name)))
    for name in ("save", "restore", "settle"):
        monkeypatch.setattr(world_module.World, name,
                            lambda self, *a, **k: illegal.append("World." + name))
    scene = load_scenario(ROOT / "test" / "test-dense-003.json")
    env = StrawberryHarvestEnv(scenarios=[scene])
    steps = []
    real_step = env.world.step
    env.world.step = lambda a: (steps.append(np.asarray(a).copy()), real_step(a))[1]
    oracle = Oracle()
    try:
        r = run_trial(env, oracle, scene, 0)
    finally:
        env.close()
        oracle.close()
    assert not illegal, illegal
    assert oracle.result.rollouts >= 1 and r.steps == len(steps)
    # the real trial's actions are the plan found in the copy, one step each
    assert all(np.array_equal(a, b) for a, b in zip(steps, oracle.result.actions))


def test_oracle_search_time_is_kept_apart_and_the_family_is_fixed():
    fam = plan_family()
    assert fam[0].pushes == 0 and fam[1] == TUNED_PUSH_PLAN and len(set(fam)) == len(fam)
    scene = load_scenario(ROOT / "test" / "test-moderate-002.json")
    env = StrawberryHarvestEnv(scenarios=[scene])
    oracle = Oracle()
    try:
        run_trial(env, oracle, scene, 1)
        first = (oracle.result.rollouts, oracle.result.plan)
        assert oracle.search_time > 0
        run_trial(env, oracle, scene, 1)
        assert (oracle.result.rollouts, oracle.result.plan) == first  # deterministic
    finally:
        env.close()
        oracle.close()


def test_certified_generation_is_deterministic_and_redraws_rejected_scenes():
    cert = Certifier(trials=1)
    try:
        m1, m2 = {}, {}
        a = generate_suite(3, "train", 3, certify=cert, manifest=m1)
        b = generate_suite(3, "train", 3, certify=cert, manifest=m2)
    finally:
        cert.close()
    assert [dumps(s) for s in a] == [dumps(s) for s in b] and m1 == m2
    assert all(s.certificate["trials"][0]["solved"] for s in a)
    assert m1 == {lvl: {"drawn": 1, "rejected": 0} for lvl in ("slight", "moderate", "dense")}
    # a certifier that rejects every other draw: each slot is redrawn once, and counted
    calls = {"n": 0}

    def picky(_s):
        calls["n"] += 1
        return {"oracle": 1, "trials": [{"trial": 0, "solved": calls["n"] % 2 == 0,
                                         "plan": None, "rollouts": 1}]}
    m3: dict = {}
    c = generate_suite(3, "train", 3, certify=picky, manifest=m3)
    assert len(c) == 3 and m3 == {lvl: {"drawn": 2, "rejected": 1}
                                  for lvl in ("slight", "moderate", "dense")}


def test_committed_suites_are_certified_and_calibrated():
    manifest = json.loads((ROOT / "manifest.json").read_text())
    for split, n in (("train", 100), ("test", 60)):
        scenes = load_suite(ROOT / split)
        assert len(scenes) == n and all(s.suite == split for s in scenes)
        for s in scenes:
            assert s.certificate and len(s.certificate["trials"]) == 3, s.id
            assert all(t["solved"] for t in s.certificate["trials"]), s.id
        for lvl, counts in manifest[split].items():
            assert counts["drawn"] - counts["rejected"] == Counter(
                s.level for s in scenes)[lvl]
            assert counts["rejected"] <= counts["drawn"] / 2
    # direct picking on the held-out suite (state, 3 trials): within ±10 points of the
    # paper's Table I per level, and falling with the level
    test = load_suite(ROOT / "test")
    env = StrawberryHarvestEnv(scenarios=test)
    rate = {}
    try:
        for lvl in ("slight", "moderate", "dense"):
            wins = [run_trial(env, make_baseline("direct"), s, k).success
                    for s in test if s.level == lvl for k in range(3)]
            rate[lvl] = 100 * sum(wins) / len(wins)
    finally:
        env.close()
    for lvl, paper in (("slight", 75.7), ("moderate", 58.3), ("dense", 45.0)):
        assert abs(rate[lvl] - paper) <= 10, rate
    assert rate["slight"] > rate["moderate"] > rate["dense"], rate


def test_scripted_push_is_tuned_on_training_scenes_only():
    test = load_suite(ROOT / "test")[:2]
    with pytest.raises(VgpaError, match="test split"):
        tune_push_plan(test, [TUNED_PUSH_PLAN], trials=1)
    train = [s for s in load_suite(ROOT / "train") if s.level == "dense"][:2]
    grid = push_grid(overshoot=(0.002, TUNED_PUSH_PLAN.overshoot))
    ranked = tune_push_plan(train, grid, trials=1)
    env = StrawberryHarvestEnv(scenarios=train)
    try:
        for score in ranked:  # the ranking is what the plans measure
            wins = [run_trial(env, PlanController(score.plan), s, 0).success for s in train]
            assert score.success == pytest.approx(sum(wins) / len(wins))
    finally:
        env.close()
    assert [s.success for s in ranked] == sorted((s.success for s in ranked), reverse=True)
    # the shipped baseline is a constant of the code, never read from a suite
    assert make_baseline("scripted-push").plan_params == TUNED_PUSH_PLAN


def test_push_plan_rejects_nonsense():
    with pytest.raises(VgpaError):
        PushPlan(axis="z")


def test_demos_record_what_the_policy_sees(tmp_path):
    d = tmp_path / "train3"
    d.mkdir()
    for f in sorted((ROOT / "train").glob("train-dense-00*.json"))[:2]:
        shutil.copy(f, d / f.name)
    out = tmp_path / "demos.npz"
    res = runner.invoke(app, ["demos", "--suite", str(d), "--out", str(out), "--trials", "1",
                              "--perception", "state"])
    assert res.exit_code == 0, res.output
    z = np.load(out)
    n = len(z["action"])
    assert z["observation"].shape[0] == n == z["achieved_goal"].shape[0] == len(z["option"])
    assert set(np.unique(z["trial_controller"])) == {"oracle", "scripted-push"}
    oracle = z["trial_controller"] == "oracle"
    assert z["trial_success"][oracle].all()  # the scenes are certified
    # the option label is the one the observation's flags and goal carry
    flags = z["observation"][:, -2:]
    assert (np.argmax(flags, axis=1) == z["option"]).all()
    assert (np.argmax(z["desired_goal"][:, :2], axis=1) == z["option"]).all()
    # a harvested trial's last option segment (the swallow) reached its sub-goal
    for t in np.flatnonzero(z["trial_success"]):
        steps = np.flatnonzero(z["trial"] == t)
        assert z["option"][steps[-1]] == 1 and z["option_reached"][steps[-1]]
    meta = json.loads(str(z["meta"]))
    assert meta["perception"] == "state" and "obs_layout" in meta
    bad = runner.invoke(app, ["demos", "--suite", str(ROOT / "test"), "--out",
                              str(tmp_path / "x.npz")])
    assert bad.exit_code == 2 and "test split" in bad.output
