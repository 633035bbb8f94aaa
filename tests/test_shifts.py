"""Domain shifts (issue 15): each shift changes the world as specified, measured in the world;
one (scene, trial seed, shift) is one world; no shift is the world as before; bad files fail
in one line."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.cli.app import app
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import CameraObserver, NoisyState
from vgpa_cli.errors import ConfigError
from vgpa_cli.perception.detectors import MaskDetector
from vgpa_cli.perception.geometry import camera_eye, gl_matrix, metric_depth, world_to_pixels
from vgpa_cli.perception.pipeline import perceive_frame
from vgpa_cli.scenarios.model import FruitSpec
from vgpa_cli.sim.camera import NO_RETURN, render
from vgpa_cli.sim.fruit import FRUIT_LINK
from vgpa_cli.sim.shift import (
    BUILT_IN, KEYS, MIN_GAP, SAMPLE_FIELD, ShiftSample, load_shift, shifted_scenario,
    shifted_trial,
)

runner = CliRunner()
ACTIONS = [np.array([0.3, -0.2, 1.0, 0.1, -0.1])] * 6 + [np.array([-0.5, 0.4, 0.6, 0.0, 0.2])] * 4


def side_obstacle(dx: float) -> FruitSpec:
    return FruitSpec(attach=(dx, 0.0, 1.0), peduncle_length=0.08, diameter=0.022, mass=0.007,
                     color=(0.45, 0.78, 0.32), placement="side")


# a target with an obstacle beneath and one at the side, 1 mm apart at the closest
SCENE = make_scenario([beneath_obstacle(gap=0.001), side_obstacle(0.0275)])


def seed_where(shift: str, field: str, neutral: float, far: float) -> int:
    """The first reset seed whose draw of `field` is more than `far` from `neutral`, so a
    test's shifted world differs clearly from the unshifted one."""
    s = load_shift(shift)
    for seed in range(200):
        if np.max(np.abs(np.atleast_1d(getattr(s.sample(seed), field)) - neutral)) > far:
            return seed
    raise AssertionError("no such seed")


def shifted_env(shift, scene=SCENE, observer=None):
    return StrawberryHarvestEnv(scenarios=[scene], observer=observer, shift=shift)


def fruit_truth(env):
    """(radius from the collision shape, mass from the dynamics, rest centre, attach point)
    of every fruit, read from PyBullet."""
    c = env.world.client
    out = []
    for f in env.world.fruits:
        radius = c.getCollisionShapeData(f.uid, FRUIT_LINK)[0][3][0]
        mass = c.getDynamicsInfo(f.uid, FRUIT_LINK)[0]
        centre = np.array(c.getLinkState(f.uid, FRUIT_LINK)[0])
        attach = np.array(c.getBasePositionAndOrientation(f.uid)[0])
        out.append((radius, mass, centre, attach))
    return out


# ---------------------------------------------------------------------------- the files
def test_built_in_shifts_say_what_the_issue_says():
    ranges = {n: {k: (r.lo, r.hi, r.log) for k, r in load_shift(n).ranges.items()}
              for n in BUILT_IN}
    assert ranges["fruit-size"] == {"fruit.radius_scale": (0.75, 1.25, False)}
    assert ranges["fruit-mass"] == {"fruit.mass_scale": (0.75, 1.25, False)}
    assert ranges["stem"] == {"stem.damping_scale": (0.5, 2.0, True),
                              "stem.length_scale": (0.8, 1.2, False),
                              "stem.buckle_scale": (0.5, 2.0, True)}
    assert ranges["camera-pose"] == {"camera.eye_offset": (-0.02, 0.02, False),
                                     "camera.rotation_deg": (-3.0, 3.0, False)}
    assert ranges["depth-noise"] == {"depth.sigma": (0.001, 0.003, False),
                                     "depth.dropout": (0.01, 0.01, False)}
    assert ranges["lighting"] == {"light.direction_offset": (-0.3, 0.3, False),
                                  "light.color_scale": (0.7, 1.3, False)}
    union = {k: v for n in BUILT_IN if n != "all" for k, v in ranges[n].items()}
    assert ranges["all"] == union and len(union) == sum(len(v) for v in KEYS.values())
    assert load_shift(None) is None and load_shift("none") is None


def test_samples_follow_the_seed_each_key_on_its_own_stream():
    everything = load_shift("all")
    assert everything.sample(11) == everything.sample(11)
    assert everything.sample(11) != everything.sample(12)
    for seed in (0, 11, 2**32 + 5):
        whole = everything.sample(seed).to_dict()
        for name in BUILT_IN[:-1]:  # `all` draws what each shift draws alone
            alone = load_shift(name).sample(seed).to_dict()
            for key in load_shift(name).ranges:
                assert whole[SAMPLE_FIELD[key]] == alone[SAMPLE_FIELD[key]], key
    draws = [everything.sample(s) for s in range(300)]
    for d in draws:
        assert 0.75 <= d.radius_scale <= 1.25 and 0.8 <= d.length_scale <= 1.2
        assert 0.5 <= d.damping_scale <= 2.0 and 0.001 <= d.depth_sigma <= 0.003
        assert max(map(abs, d.eye_offset)) <= 0.02 and max(map(abs, d.rotation_deg)) <= 3.0
        assert all(0.7 <= c <= 1.3 for c in d.light_color)
    # log-uniform: ×0.5 and ×2 alike, median ×1
    assert np.median([d.damping_scale for d in draws]) == pytest.approx(1.0, abs=0.12)
    assert ShiftSample.from_dict(draws[0].to_dict()) == draws[0]


# ---------------------------------------------------------------------------- physical shifts
def test_fruit_size_scales_the_collision_radii_and_keeps_fruit_apart():
    seed = seed_where("fruit-size", "radius_scale", 1.0, 0.15)
    env = shifted_env("fruit-size")
    env.reset(seed=seed)
    k = env.shift_sample.radius_scale
    truth = fruit_truth(env)
    for spec, (radius, mass, _, _) in zip(SCENE.fruits, truth):
        assert radius == pytest.approx(spec.radius * k, rel=1e-9)
        assert mass == pytest.approx(spec.mass, rel=1e-9)
    for (ra, _, ca, _), (rb, _, cb, _) in itertools.combinations(truth, 2):
        assert np.linalg.norm(ca - cb) - ra - rb >= MIN_GAP * 0.99
    assert np.allclose(truth[0][3], SCENE.target.attach)  # the target hangs where it did
    env.close()


def test_fruit_mass_scales_the_dynamics_masses():
    seed = seed_where("fruit-mass", "mass_scale", 1.0, 0.15)
    env = shifted_env("fruit-mass")
    env.reset(seed=seed)
    k = env.shift_sample.mass_scale
    for spec, (radius, mass, centre, attach) in zip(SCENE.fruits, fruit_truth(env)):
        assert mass == pytest.approx(spec.mass * k, rel=1e-9)
        assert radius == pytest.approx(spec.radius, rel=1e-9)
        assert np.allclose(centre, spec.rest_position, atol=1e-9)
    env.close()


def test_stem_scales_length_and_hinge_damping():
    seed = seed_where("stem", "length_scale", 1.0, 0.12)
    env = shifted_env("stem", scene=make_scenario([side_obstacle(0.04)]))
    env.reset(seed=seed)
    s = env.shift_sample
    for spec, (_, _, centre, attach) in zip(env.scenarios[0].fruits, fruit_truth(env)):
        length = float(np.linalg.norm(attach - centre))
        assert length == pytest.approx(spec.peduncle_length * s.length_scale, rel=1e-6)
    # PyBullet cannot report a joint damping set by changeDynamics: measure it. Spin each
    # hinge at rest for one physics step; the velocity lost beyond what an undamped hinge
    # loses (linear in the damping, measured) is the hinge damping, here ×damping_scale.
    world, scene = env.world, env.world.scenario
    shifted, nominal = world.fruit_cfg, env.cfg.fruit
    undamped = dataclasses.replace(nominal, damping_ratio=0.0)

    def loss(cfg, fruit: int, hinge: int) -> float:
        world.load(scene, fruit=cfg)
        uid = world.fruits[fruit].uid
        world.client.resetJointState(uid, hinge, 0.0, targetVelocity=1.0)
        world.client.stepSimulation()
        return 1.0 - world.client.getJointState(uid, hinge)[1]

    for fruit, hinge in itertools.product((0, 1), (0, 1)):
        free = loss(undamped, fruit, hinge)
        ratio = (loss(shifted, fruit, hinge) - free) / (loss(nominal, fruit, hinge) - free)
        assert ratio == pytest.approx(s.damping_scale, rel=1e-3)
    env.close()


def test_stem_scales_the_buckle_force_measured_by_pushing_up():
    """Push the target straight up with a force between the nominal and the shifted buckle
    force: the shifted stem holds it (stiffer) or gives (softer), the nominal one the
    opposite."""
    seed = seed_where("stem", "buckle_scale", 1.0, 0.4)
    env = shifted_env("stem", scene=make_scenario())

    def rise(push: float, shifted: bool) -> float:
        env.shift = load_shift("stem" if shifted else None)
        env.reset(seed=seed)
        f, c = env.world.fruits[0], env.world.client
        for _ in range(240):
            p = c.getLinkState(f.uid, FRUIT_LINK)[0]
            c.applyExternalForce(f.uid, FRUIT_LINK, [0, 0, f.spec.mass * 9.81 + push], p,
                                 c.WORLD_FRAME)
            c.stepSimulation()
        return c.getJointState(f.uid, FRUIT_LINK)[0]

    nominal = env.cfg.fruit.buckle_force
    k = load_shift("stem").sample(seed).buckle_scale
    between = nominal * math.sqrt(k)  # geometric mean: between the two thresholds
    held, gave = (rise(between, True), rise(between, False))
    if k < 1:
        held, gave = gave, held
    assert held < 1e-3 and gave > 0.01
    assert rise(0.8 * nominal * k, True) < 1e-3 and rise(1.2 * nominal * k, True) > 0.01
    env.close()


def test_scaled_fruit_never_start_inside_each_other(suites):
    """At the corners of the size and length ranges, on every seed-0 scene: fruit at least
    MIN_GAP apart, the target where the factors put it, obstacles moved only a little, and
    the cup as far below the lowest fruit as before."""
    scenes = [s for suite in suites.values() for s in suite]
    moves = []
    for rs, ls in itertools.product((0.75, 1.25), (0.8, 1.2)):
        sample = ShiftSample("corner", 0, radius_scale=rs, length_scale=ls)
        for s in scenes:
            t = shifted_scenario(s, sample)
            for a, b in itertools.combinations(t.fruits, 2):
                gap = np.linalg.norm(np.subtract(a.rest_position, b.rest_position))
                assert gap - a.radius - b.radius >= MIN_GAP * 0.999, s.id
            assert t.target.attach == s.target.attach
            assert t.target.peduncle_length == pytest.approx(s.target.peduncle_length * ls)
            for o0, o1 in zip(s.obstacles, t.obstacles):
                where = np.subtract(o0.attach, (0, 0, o0.peduncle_length * ls))
                moves.append(float(np.linalg.norm(np.subtract(o1.rest_position, where))))
            low0 = min(f.rest_position[2] - f.radius for f in s.fruits)
            low1 = min(f.rest_position[2] - f.radius for f in t.fruits)
            clearance0 = low0 - s.gripper_start.position[2]
            assert low1 - t.gripper_start.position[2] == pytest.approx(clearance0)
    assert max(moves) < 0.012


def test_shifted_fruit_at_rest_stay_put(suites):
    """docs/design.md §2 under the physical shifts at their extremes: a dense cluster of big
    fruit on short, lightly damped stems does not move by itself."""
    env = StrawberryHarvestEnv(scenarios=suites["test"][-3:])
    world = env.world
    sample = ShiftSample("corner", 0, radius_scale=1.25, mass_scale=1.25, length_scale=0.8,
                         damping_scale=0.5, buckle_scale=0.5)
    for s in suites["test"][-3:]:
        trial = shifted_trial(sample, s, env.cfg)
        start = world.load(trial.scenario, fruit=trial.fruit)
        end = world.settle(2.0)
        for a, b in zip(start.fruits, end.fruits):
            assert np.linalg.norm(a.position - b.position) < 1e-3, s.id
        assert world.outcome(end).reason is None
    env.close()


# ---------------------------------------------------------------------------- sensor shifts
def test_camera_pose_knocks_the_camera_and_perception_keeps_the_calibration():
    seed = seed_where("camera-pose", "eye_offset", 0.0, 0.012)
    scene = make_scenario()
    env = shifted_env("camera-pose", scene=scene, observer=CameraObserver("mask"))
    env.reset(seed=seed)
    s = env.shift_sample
    frame = env.observer.frame
    calibrated = env.world.camera_pose()
    # perception is handed the calibrated view; the image came from the knocked one
    assert frame.view == tuple(env.world.client.computeViewMatrix(
        list(calibrated.eye), list(calibrated.target), list(calibrated.up)))
    assert frame.true_view is not None
    offset = camera_eye(frame.true_view) - camera_eye(frame.view)
    assert np.allclose(offset, s.eye_offset, atol=1e-6)
    assert max(abs(v) for v in offset) <= 0.02 + 1e-9
    # turned by pan and tilt: the optical axes differ by acos(cos pan · cos tilt) (PyBullet
    # keeps its matrices in float32)
    z_true, z_cal = gl_matrix(frame.true_view)[2, :3], gl_matrix(frame.view)[2, :3]
    pan, tilt, _ = np.radians(s.rotation_deg)
    assert float(z_true @ z_cal) == pytest.approx(math.cos(pan) * math.cos(tilt), abs=1e-6)
    # the target's pixels are where the true view puts it, not where the calibrated one does
    target = env.world_state.target.position
    ripe = [d for d in MaskDetector(env.world.fruit_uid_labels()).detect(frame)
            if d.label == "ripe"][0]  # the target's own pixels, its peduncle cut off
    centroid = (ripe.rows.mean(), ripe.cols.mean())
    r_t, c_t, _ = world_to_pixels(target, frame.true_view, frame.projection, 320, 240)
    r_c, c_c, _ = world_to_pixels(target, frame.view, frame.projection, 320, 240)
    assert np.hypot(centroid[0] - r_t[0], centroid[1] - c_t[0]) < 1.0
    assert np.hypot(centroid[0] - r_c[0], centroid[1] - c_c[0]) > 4.0
    # so the perceived target is off by about the knock, even with the ground-truth mask
    assert np.linalg.norm(env.perceived.target - target) > 0.005
    env.close()


def test_depth_noise_statistics_against_an_unshifted_render():
    seed = seed_where("depth-noise", "depth_sigma", 0.0, 0.002)
    env = shifted_env("depth-noise", observer=CameraObserver("mask"))
    env.reset(seed=seed)
    s = env.shift_sample
    world, cfg = env.world, env.cfg.camera
    noisy = world.render_camera()
    clean = render(world.client, cfg, world.camera_pose())
    assert np.array_equal(noisy.rgb, clean.rgb) and noisy.view == clean.view
    assert np.array_equal(noisy.segmentation, clean.segmentation)
    hit = clean.depth < NO_RETURN
    dropped = noisy.depth >= NO_RETURN
    assert np.array_equal(noisy.depth[~hit], clean.depth[~hit])  # the background stays far
    share = (dropped & hit).sum() / hit.sum()
    assert share == pytest.approx(s.depth_dropout, abs=0.003)
    kept = hit & ~dropped
    err = metric_depth(noisy.depth[kept], cfg.near, cfg.far) - metric_depth(
        clean.depth[kept], cfg.near, cfg.far)
    assert abs(err.mean()) < 1e-4
    assert err.std() == pytest.approx(s.depth_sigma, rel=0.05)
    # a function of the trial and the control step: the same twice, new after a step
    assert np.array_equal(world.render_camera().depth, noisy.depth)
    env.step(np.zeros(5))
    assert not np.array_equal(world.render_camera().depth, noisy.depth)
    env.close()


def test_perception_ignores_pixels_with_no_depth_return(tmp_path):
    """5 % of the pixels dropped and no Gaussian noise: the target is still found to within
    a millimetre (a dropped pixel back-projected would sit 2 m away inside its sphere fit)."""
    f = tmp_path / "dropout.toml"
    f.write_text("[depth]\ndropout = 0.05\n")
    env = shifted_env(f, observer=CameraObserver("mask"))
    env.reset(seed=0)
    frame = env.observer.frame
    assert (frame.depth >= NO_RETURN).mean() > 0.04
    fp = perceive_frame(frame, MaskDetector(env.world.fruit_uid_labels()), env.cfg.task)
    assert np.linalg.norm(fp.target.position - env.world_state.target.position) < 1e-3
    env.close()


def test_lighting_changes_the_light_and_nothing_else():
    seed = seed_where("lighting", "light_color", 1.0, 0.15)
    env = shifted_env("lighting")
    env.reset(seed=seed)
    s = env.shift_sample
    nominal = np.array(env.cfg.camera.light_direction)
    assert np.all(np.abs(np.array(s.light_direction) - nominal)
                  <= 0.3 * np.linalg.norm(nominal) + 1e-12)
    world = env.world
    lit = world.render_camera()
    plain = render(world.client, env.cfg.camera, world.camera_pose())
    assert np.array_equal(lit.depth, plain.depth) and lit.view == plain.view
    assert np.array_equal(lit.segmentation, plain.segmentation)
    assert np.abs(lit.rgb.astype(int) - plain.rgb).max() > 10
    env.close()


# ---------------------------------------------------------------------------- determinism
def _rollout(env, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs["observation"].tobytes()]
    for a in ACTIONS:
        obs, *_ = env.step(a)
        out.append(obs["observation"].tobytes() + obs["achieved_goal"].tobytes())
    return out, env.world.render_camera().depth.tobytes()


def test_same_scene_trial_and_shift_is_the_identical_world_twice():
    a = shifted_env("all", observer=CameraObserver("color"))
    b = shifted_env("all", observer=CameraObserver("color"))
    first = _rollout(a, 7)
    assert _rollout(a, 7) == first  # the same env again
    assert _rollout(b, 7) == first  # another env (another method would hold its own)
    assert a.shift_sample == b.shift_sample
    assert _rollout(a, 8) != first and a.shift_sample != b.shift_sample
    a.close()
    b.close()


def test_no_shift_is_the_world_as_before(tmp_path):
    """A shift whose every key is neutral is the unshifted world, byte for byte; and a shift
    never touches np_random: under the noise-model observer (which draws from it every step)
    a camera-only shift leaves the observations of a trial exactly as they were."""
    neutral = tmp_path / "neutral.toml"
    neutral.write_text("\n".join(
        [f"[{section}]\n" + "\n".join(f"{k} = {spec.neutral}" for k, spec in keys.items())
         for section, keys in KEYS.items()]) + "\n")
    plain = _rollout(shifted_env(None, observer=CameraObserver("color")), 3)
    assert _rollout(shifted_env(neutral, observer=CameraObserver("color")), 3) == plain
    noisy = _rollout(shifted_env(None, observer=NoisyState()), 3)[0]
    assert _rollout(shifted_env("camera-pose", observer=NoisyState()), 3)[0] == noisy
    assert _rollout(shifted_env("lighting", observer=NoisyState()), 3)[0] == noisy


def test_a_shifted_env_keeps_the_gymnasium_contract():
    from gymnasium.utils.env_checker import check_env
    env = shifted_env("all")
    check_env(env, skip_render_check=True)  # among others: one seed, one reset
    env.close()


def test_unseeded_resets_follow_the_last_seeded_one():
    a, b = shifted_env("stem"), shifted_env("stem")
    for env in (a, b):
        env.reset(seed=5)
    draws = [(a.reset()[0], a.shift_sample, b.reset()[0], b.shift_sample) for _ in range(3)]
    assert all(sa == sb for _, sa, _, sb in draws)
    assert len({d[1].seed for d in draws}) == 3


# ---------------------------------------------------------------------------- bad input
BAD = {
    "unknown section": ("[fruits]\nradius_scale = [0.9, 1.1]\n", "'fruits'"),
    "unknown key": ("[stem]\nlenght_scale = [0.9, 1.1]\n", "'stem.lenght_scale'"),
    "wrong type": ("[fruit]\nradius_scale = \"big\"\n", "'fruit.radius_scale'"),
    "out of range": ("[depth]\nsigma = [0.0, 0.2]\n", "'depth.sigma'"),
    "lo above hi": ("[camera]\neye_offset = [0.02, -0.02]\n", "'camera.eye_offset'"),
    "log from zero": ("[stem]\ndamping_scale = { range = [0.0, 2.0], log = true }\n",
                      "'stem.damping_scale'"),
    "not TOML": ("[stem\n", "not valid TOML"),
    "includes itself": ("include = [\"bad.toml\"]\n", "includes itself"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_shift_file_is_one_line_error_and_exit_2(tmp_path, case):
    text, names = BAD[case]
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_shift(bad)
    assert str(bad) in str(e.value) and names in str(e.value) and "\n" not in str(e.value)
    res = runner.invoke(app, ["shifts", "show", str(bad)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert res.output.startswith("error: ") and res.output.count("\n") == 1


def test_shifts_commands(tmp_path):
    res = runner.invoke(app, ["shifts", "list"])
    assert res.exit_code == 0 and all(n in res.output for n in BUILT_IN)
    res = runner.invoke(app, ["shifts", "show", "stem", "--seed", "4", "--json"])
    assert res.exit_code == 0
    assert ShiftSample.from_dict(json.loads(res.output)) == load_shift("stem").sample(4)
    res = runner.invoke(app, ["shifts", "show", "camera-pose"])
    assert res.exit_code == 0 and "camera.rotation_deg" in res.output
    res = runner.invoke(app, ["shifts", "show", "fruit-sise"])
    assert res.exit_code == 2 and "unknown shift 'fruit-sise'" in res.output
    for cmd in (["shifts", "list"], ["shifts", "show"]):
        res = runner.invoke(app, [*cmd, "--help"])
        assert res.exit_code == 0 and "Example" in res.output


def test_perception_benchmark_reports_each_shift(tmp_path, suites):
    """benchmarks/perception.py --shift on a tiny budget: a row per shift, JSON and markdown."""
    import argparse
    import importlib.util

    from vgpa_cli.scenarios.io import write_scenario

    for split in ("train", "test"):
        write_scenario(suites[split][0], tmp_path / "suite" / split)
    spec = importlib.util.spec_from_file_location("perception_bench", "benchmarks/perception.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "perception.json"
    bench.run(argparse.Namespace(
        suite=str(tmp_path / "suite"), detector="color", weights=None, out=str(out),
        noise_out=str(tmp_path / "noise.json"), pushes=0, seed=0, limit=0, split="both",
        shift=["camera-pose,depth-noise", "lighting"]))
    result = json.loads(out.read_text())
    assert list(result["by_shift"]) == ["none", "camera-pose", "depth-noise", "lighting"]
    for row in result["by_shift"].values():
        assert row["frames"] == 2 and 0.0 <= row["recall"] <= 1.0
    # the knocked camera moves the perceived target; the unshifted one is sub-millimetre
    assert result["by_shift"]["none"]["target_error_mm"] < 1.0
    assert result["by_shift"]["camera-pose"]["target_error_mm"] > 3.0
    table = out.with_suffix(".md").read_text()
    assert all(f"| {name} |" in table for name in result["by_shift"])
