"""Perception (issue 3, the paper's Sec. III-A): geometry, detectors, ROI, noise, observers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.cli.app import app
from vgpa_cli.config import CameraConfig, TaskConfig
from vgpa_cli.envs.observers import CameraObserver, GroundTruth, NoisyState, make_observer
from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.detectors import (
    ColorDetector, MaskDetector, depth_edges, depth_noise, light_gains, make_detector,
)
from vgpa_cli.perception.geometry import metric_depth, pixels_to_world, world_to_pixels
from vgpa_cli.perception.noise import NoiseModel
from vgpa_cli.perception.pipeline import perceive_frame
from vgpa_cli.perception.roi import GRASP, PUSH, in_roi, occlusion_level, vision_guided_option
from vgpa_cli.perception.visibility import ray_visibility
from vgpa_cli.scenarios.model import FruitSpec
from vgpa_cli.sim.camera import NO_RETURN, CameraPose, Frame, noisy_depth
from vgpa_cli.sim.world import World

TASK = TaskConfig()
CAM = CameraConfig()


@pytest.fixture(scope="module")
def world():
    w = World()
    yield w
    w.close()


def side_obstacle(dx: float, white: bool = False) -> FruitSpec:
    """An unripe fruit at the target's height (z = 0.92), `dx` along the gutter."""
    colour = (0.90, 0.92, 0.75) if white else (0.45, 0.78, 0.32)
    return FruitSpec(attach=(dx, 0.0, 1.0), peduncle_length=0.08, diameter=0.022, mass=0.007,
                     color=colour, placement="side")


# ---------------------------------------------------------------------------- geometry
def test_metric_depth_inverts_the_depth_buffer():
    # hand-worked: near 0.05, far 2.0, a point 0.35 m along the axis has
    # d = far (z − near) / (z (far − near)) = 2·0.30 / (0.35·1.95) = 0.879121
    assert metric_depth(0.879121, 0.05, 2.0) == pytest.approx(0.35, abs=1e-6)
    assert metric_depth(0.0, 0.05, 2.0) == pytest.approx(0.05)
    assert metric_depth(1.0, 0.05, 2.0) == pytest.approx(2.0)


def test_back_projection_of_a_synthetic_frame_within_1mm(world):
    """A camera at the origin looking along +y; a point 0.35 m in front, seen at pixel
    (row 100, col 200). By hand (f = 120 / tan 29° = 216.49 px; corner convention):
    x = (200 − 160)·0.35/f = 64.67 mm, z = (120 − 1 − 100)·0.35/f = 30.72 mm."""
    c = world.client
    view = c.computeViewMatrix([0, 0, 0], [0, 1, 0], [0, 0, 1])
    proj = c.computeProjectionMatrixFOV(fov=CAM.fov_deg, aspect=CAM.width / CAM.height,
                                        nearVal=CAM.near, farVal=CAM.far)
    f = 120.0 / math.tan(math.radians(29.0))
    d = CAM.far * (0.35 - CAM.near) / (0.35 * (CAM.far - CAM.near))
    depth = np.full((CAM.height, CAM.width), d, dtype=np.float32)
    frame = Frame(rgb=np.zeros((240, 320, 3), np.uint8), depth=depth,
                  segmentation=np.full((240, 320), -1, np.int32), view=tuple(view),
                  projection=tuple(proj), near=CAM.near, far=CAM.far,
                  pose=CameraPose((0, 0, 0), (0, 1, 0)))
    p = pixels_to_world([100], [200], [frame.depth[100, 200]], frame.view, frame.projection,
                        320, 240)[0]
    expected = np.array([40 * 0.35 / f, 0.35, 19 * 0.35 / f])
    assert np.linalg.norm(p - expected) < 1e-3
    # and the projection goes back to the same pixel and depth value
    rows, cols, dd = world_to_pixels(p, frame.view, frame.projection, 320, 240)
    assert (rows[0], cols[0]) == pytest.approx((100.0, 200.0), abs=1e-6)
    assert dd[0] == pytest.approx(d, abs=1e-6)


# ---------------------------------------------------------------------------- detectors
def _scene(world, obstacles):
    state = world.load(make_scenario(list(obstacles)))
    return state, world.render_camera()


@pytest.mark.parametrize("kind", ["color", "mask"])
def test_detectors_find_each_fruit_with_its_class_and_centre(world, kind):
    obstacles = [beneath_obstacle(), side_obstacle(0.032), side_obstacle(-0.033, white=True)]
    state, frame = _scene(world, obstacles)
    det = ColorDetector() if kind == "color" else MaskDetector(world.fruit_uid_labels())
    fp = perceive_frame(frame, det, TASK)
    assert fp.target is not None
    assert np.linalg.norm(fp.target.position - state.target.position) < 2e-3
    # exactly three obstacles: the peduncles (same green as the fruit) are not detections
    assert len(fp.obstacles) == 3
    for o in state.obstacles:
        nearest = min(np.linalg.norm(e.position - o.position) for e in fp.obstacles)
        assert nearest < 2e-3
    assert all(d.label in ("ripe", "unripe") and 0 < d.score <= 1 for d in det.detect(frame))


def test_color_detector_allows_for_the_frames_depth_noise(world):
    """Depth noise (the depth-noise shift's worst σ, 3 mm, and 1 % dropout) used to shred the
    masks at the 3 mm depth-edge cut. The detector measures σ̂ from the frame itself (≈ 0 on
    a clean one, ≈ σ on a noisy one) and cuts a median-filtered depth: the target's mask
    stays whole and every fruit is found. A clean frame's edges are exactly the raw cut's."""
    obstacles = [beneath_obstacle(), side_obstacle(0.032), side_obstacle(-0.033, white=True)]
    state, frame = _scene(world, obstacles)
    clean = ColorDetector().masks(frame)
    fruit = clean["ripe"] | clean["unripe"]
    z = metric_depth(frame.depth, frame.near, frame.far)
    assert depth_noise(z, fruit) < 0.3e-3  # the fruit's own curvature, ~0.1 mm
    assert np.array_equal(depth_edges(frame.depth, frame.near, frame.far, 0.003, fruit),
                          depth_edges(frame.depth, frame.near, frame.far, 0.003))
    for sigma in (0.001, 0.003):
        depth = noisy_depth(frame.depth, frame.near, frame.far, sigma, 0.01,
                            np.random.default_rng(0))
        noisy = dataclasses.replace(frame, depth=depth)
        zn = metric_depth(depth, frame.near, frame.far)
        assert depth_noise(zn, fruit & (depth < NO_RETURN)) == pytest.approx(sigma, rel=0.1)
        raw = depth_edges(depth, frame.near, frame.far, 0.003)
        aware = depth_edges(depth, frame.near, frame.far, 0.003, fruit & (depth < NO_RETURN))
        if sigma == 0.003:  # the raw cut: 54 % of the target's pixels are "edges"
            assert (raw & clean["ripe"]).sum() > 0.3 * clean["ripe"].sum()
        assert (aware & clean["ripe"]).sum() < 0.05 * clean["ripe"].sum()  # dropout, ~2 %
        ripe = [d for d in ColorDetector().detect(noisy) if d.label == "ripe"]
        assert max(d.n_pixels for d in ripe) >= 0.9 * clean["ripe"].sum()  # one piece
        fp = perceive_frame(noisy, ColorDetector(), TASK)
        assert fp.target is not None and fp.option == PUSH  # the beneath obstacle is in the ROI
        # the sphere fit sees the noise itself: measured 1.1 mm at σ = 1 mm, 4.0 at 3 mm
        assert np.linalg.norm(fp.target.position - state.target.position) < 2.0 * sigma + 1e-3
        # every obstacle found (the sphere fit may split a few-pixel piece off a noisy one)
        for o in state.obstacles:
            assert min(np.linalg.norm(e.position - o.position) for e in fp.obstacles) < 0.010


def test_color_detector_balances_a_tinted_light(world):
    """The lighting shift scales the light's channels by 0.7-1.3. TinyRenderer's ambient
    part (0.6 of a lit pixel) stays white, so the image moves by k·(L_c − 1) with k the lit
    share (≈ 0.3 on the cup): the gains the cup gives are 1 / (1 + k(L_c − 1)), one k for
    every channel. Light (1.3, 0.7, 1.0): measured gains 0.921, 1.093, 0.998 (k = 0.29).
    Balanced, the tinted frame's detections are the white frame's; raw, the stems and the
    cup turn into unripe blobs. A white frame takes the raw path, untouched."""
    obstacles = [beneath_obstacle(), side_obstacle(0.032), side_obstacle(-0.033, white=True)]
    state, white = _scene(world, obstacles)
    light = np.array([1.3, 0.7, 1.0])
    tinted = world.render_camera(light_color=tuple(light))
    g = light_gains(tinted.rgb)
    k = np.mean([(1.0 / g[c] - 1.0) / (light[c] - 1.0) for c in (0, 1)])
    assert 0.2 < k < 0.4
    assert 1.0 / g == pytest.approx(1.0 + k * (light - 1.0), abs=0.01)
    assert g[0] < 0.95 and g[1] > 1.05 and abs(g[2] - 1.0) < 0.01

    def found(frame, det):
        return sorted((d.label, d.centre_px) for d in det.detect(frame))

    ref = found(white, ColorDetector())
    assert len(ref) == 4
    got = found(tinted, ColorDetector())
    assert [lab for lab, _ in got] == [lab for lab, _ in ref]  # no extra unripe blob
    assert all(np.hypot(a[0] - b[0], a[1] - b[1]) < 1.5 for (_, a), (_, b) in zip(got, ref))
    fp = perceive_frame(tinted, ColorDetector(), TASK)
    assert fp.target is not None
    assert np.linalg.norm(fp.target.position - state.target.position) < 2e-3
    assert len(found(tinted, ColorDetector(white_balance=False))) > len(ref)  # the failure
    # the white light: gains within 0.002 of 1 (tolerance 0.01), raw path, the same masks
    assert np.abs(light_gains(white.rgb) - 1.0).max() < 0.002
    assert ColorDetector().balanced(white) is white.rgb
    a, b = ColorDetector().masks(white), ColorDetector(white_balance=False).masks(white)
    assert all(np.array_equal(a[lab], b[lab]) for lab in a)


def test_color_detector_sees_nothing_in_an_empty_frame(world):
    _, frame = _scene(world, [])
    frame.rgb[:] = 255  # white background only
    assert ColorDetector().detect(frame) == []


def test_make_detector_names_and_errors(world):
    assert isinstance(make_detector("color"), ColorDetector)
    assert isinstance(make_detector("mask", world=world), MaskDetector)
    with pytest.raises(VgpaError):
        make_detector("mask")
    with pytest.raises(VgpaError):
        make_detector("sift")


# ---------------------------------------------------------------------------- ROI
def test_roi_geometry_by_hand():
    t = (0.0, 0.0, 0.92)
    assert in_roi(t, (0.0, 0.0, 0.92 - 0.03), TASK)        # beneath
    assert in_roi(t, (0.039, 0.0, 0.92), TASK)              # 39 mm aside: inside the 40 mm
    assert not in_roi(t, (0.030, 0.030, 0.92), TASK)        # 42.4 mm aside
    assert not in_roi(t, (0.0, 0.0, 0.92 + 0.016), TASK)    # above the 15 mm top
    assert not in_roi(t, (0.0, 0.0, 0.92 - 0.121), TASK)    # below the 120 mm bottom
    beneath, left, right = (0.0, 0.0, 0.89), (-0.03, 0.0, 0.92), (0.03, 0.0, 0.92)
    assert occlusion_level(t, [], TASK) == "none"
    assert occlusion_level(t, [beneath], TASK) == "slight"
    assert occlusion_level(t, [right], TASK) == "slight"
    assert occlusion_level(t, [beneath, right], TASK) == "moderate"
    assert occlusion_level(t, [beneath, left, right], TASK) == "dense"
    assert occlusion_level(t, [beneath, (0.2, 0.0, 0.92)], TASK) == "slight"  # far: not counted


@pytest.mark.parametrize("obstacles, option", [
    ([beneath_obstacle()], PUSH),            # obstacle beneath the target → push
    ([side_obstacle(0.065)], GRASP),         # obstacle far to the side → grasp
    ([], GRASP),
])
def test_vision_guided_option_from_the_camera(world, obstacles, option):
    state, frame = _scene(world, obstacles)
    fp = perceive_frame(frame, ColorDetector(), TASK)
    assert fp.option == option
    truth = vision_guided_option(state.target.position, [o.position for o in state.obstacles],
                                 TASK)
    assert truth == option


# ---------------------------------------------------------------------------- visibility
def test_ray_visibility_by_hand():
    eye = np.zeros(3)
    # a fruit straight behind another of the same size, farther away: hidden wholly
    vis = ray_visibility(eye, [(0, 0.3, 0), (0, 0.4, 0)], [0.01, 0.01])
    assert vis[0] == 1.0 and vis[1] == 0.0
    # side by side 3 radii apart: both wholly visible
    vis = ray_visibility(eye, [(0, 0.3, 0), (0.03, 0.3, 0)], [0.01, 0.01])
    assert vis.tolist() == [1.0, 1.0]
    # a cup (30 mm radius) standing between the camera and a fruit hides it
    cup = (np.array([0, 0.2, 0.0]), np.array([0, 0, 1.0]), 0.03, 0.05, 0.02)
    assert ray_visibility(eye, [(0, 0.3, 0)], [0.01], cup)[0] == 0.0


# ---------------------------------------------------------------------------- noise model
def _records():
    # level moderate, visibility 0.9: errors x = +1, +3 mm (bias 2, sd 1.414), y = z = 0
    out = [{"level": "moderate", "visibility": 0.9, "detected": True,
            "error": [e, 0.0, 0.0]} for e in (0.001, 0.003) * 6]
    # level moderate, visibility 0.1: 12 fruit, 3 found
    out += [{"level": "moderate", "visibility": 0.1, "detected": i < 3,
             "error": [0.0, 0.0, 0.0] if i < 3 else None} for i in range(12)]
    return out


def test_noise_model_fit_by_hand(tmp_path):
    m = NoiseModel.fit(_records())
    b = m.bins["moderate/3"]
    assert b.n == 12 and b.detect_rate == 1.0
    assert b.bias[0] == pytest.approx(0.002)
    assert b.std[0] == pytest.approx(math.sqrt(12 * 1e-6 / 11))  # sample sd, ddof 1
    assert m.bins["moderate/0"].detect_rate == pytest.approx(0.25)
    # the rate of a bin of barely visible fruit is its own; its error comes from a wider bin
    rate, err_bin = m.lookup("moderate", 0.1)
    assert rate == pytest.approx(0.25) and err_bin.n_detected >= 10
    again = NoiseModel.load(m.save(tmp_path / "n.json"))
    assert again.bins["moderate/3"].bias == pytest.approx(b.bias)


def test_noise_model_files_fail_in_one_line(tmp_path):
    with pytest.raises(VgpaError, match="not found"):
        NoiseModel.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(VgpaError, match="not JSON"):
        NoiseModel.load(bad)


def test_shipped_noise_model_loads():
    m = NoiseModel.load()
    assert m.bins["all/all"].n > 100
    assert m.bins["all/3"].detect_rate > 0.95  # well-visible fruit are found


# ---------------------------------------------------------------------------- observers
def test_noisy_state_same_seed_same_noise(world):
    world.load(make_scenario([beneath_obstacle()]))
    state = world.state()
    runs = []
    for seed in (7, 7, 8):
        obs = NoisyState(NoiseModel.fit(_records()))
        obs.reset(world, np.random.default_rng(seed))
        runs.append([obs.perceive(world, state).target for _ in range(3)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    assert not np.allclose(np.array(runs[0]), np.array(runs[2]))
    # the noise is perception-sized: within a few mm of the truth
    assert np.linalg.norm(runs[0][0] - state.target.position) < 0.01


class _Blinking:
    """A detector that sees the scene on its first call only."""

    name = "blinking"

    def __init__(self, world):
        self.inner = MaskDetector(source=world.fruit_uid_labels)
        self.calls = 0

    def detect(self, frame):
        self.calls += 1
        return self.inner.detect(frame) if self.calls == 1 else []


def test_camera_observer_every_and_fallback(world):
    state = world.load(make_scenario([beneath_obstacle()]))
    det = _Blinking(world)
    obs = CameraObserver(det, every=3)
    obs.reset(world, np.random.default_rng(0))
    first = obs.perceive(world, state)
    assert np.linalg.norm(first.target - state.target.position) < 2e-3
    assert first.compute_time > 0
    for _ in range(2):  # in between: no new frame, the last estimate, no compute time
        p = obs.perceive(world, state)
        assert p.compute_time == 0.0
    assert det.calls == 1
    lost = obs.perceive(world, state)  # re-perceives, sees nothing: keeps the last target
    assert det.calls == 2
    np.testing.assert_array_equal(lost.target, first.target)


def test_make_observer_kinds():
    assert isinstance(make_observer("state"), GroundTruth)
    assert isinstance(make_observer("noisy"), NoisyState)
    assert isinstance(make_observer("camera", detector="color"), CameraObserver)
    with pytest.raises(VgpaError, match="unknown observer"):
        make_observer("lidar")


def test_env_runs_on_the_camera_observer():
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv

    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle()])],
                               observer=make_observer("camera"))
    env.reset(seed=0)
    assert env.vision_guided_option() == PUSH
    env.step(np.zeros(5, dtype=np.float32))
    assert env.compute_time > 0
    env.close()


# ---------------------------------------------------------------------------- CLI
def test_show_draws_the_overlay_and_rejects_a_bad_detector(tmp_path, suites):
    from vgpa_cli.scenarios.io import write_scenario

    path = write_scenario(suites["test"][45], tmp_path)
    runner = CliRunner()
    help_text = runner.invoke(app, ["scenarios", "show", "--help"]).output
    assert "Example" in help_text and "--detector" in help_text
    out = tmp_path / "scene.png"
    res = runner.invoke(app, ["scenarios", "show", str(path), "--png", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000
    res = runner.invoke(app, ["scenarios", "show", str(path), "--png", str(out),
                              "--detector", "sift"])
    assert res.exit_code == 2 and "unknown detector" in res.output


def test_box_only_detections_are_localised_from_depth(world):
    """A box-only detector (YOLO's kind): the pipeline finds the surface inside the box."""
    state, frame = _scene(world, [side_obstacle(0.045)])

    class BoxesOnly:
        name = "boxes"

        def detect(self, frame):
            dets = MaskDetector(world.fruit_uid_labels()).detect(frame)
            for d in dets:
                d.rows = d.cols = None
            return dets

    fp = perceive_frame(frame, BoxesOnly(), TASK)
    assert fp.target is not None and len(fp.obstacles) == 1
    assert np.linalg.norm(fp.target.position - state.target.position) < 2e-3
    assert np.linalg.norm(fp.obstacles[0].position - state.obstacles[0].position) < 2e-3
