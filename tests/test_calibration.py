"""The camera calibrates itself from the cup (issue 27): a knock it is given is recovered on
rendered frames, a cup out of view keeps the nominal pose and says why, the evaluation
records what it did, and the observer keeps what its own cup hides."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.cli.app import app
from vgpa_cli.config import GripperConfig, PerceptionConfig, WorldConfig
from vgpa_cli.db import Store
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import CameraObserver
from vgpa_cli.errors import ConfigError
from vgpa_cli.perception.detectors import ColorDetector
from vgpa_cli.perception.extrinsics import FAILURES, calibrate, pose_error
from vgpa_cli.perception.pipeline import Cup, in_cup, perceive_frame, pushed_by_cup
from vgpa_cli.reports.table1 import method_label, table1
from vgpa_cli.scenarios.io import write_scenario
from vgpa_cli.sim.camera import CameraShift
from vgpa_cli.sim.world import World

KNOCK = CameraShift(eye_offset=(0.013, -0.016, 0.011), rotation_deg=(2.4, -1.8, 1.1))
"""A knock inside camera-pose's ranges (±2 cm, ±3°)."""


@pytest.fixture(scope="module")
def world():
    w = World(WorldConfig())
    yield w
    w.close()


def test_a_known_knock_is_recovered_on_a_rendered_frame(world):
    world.load(make_scenario([beneath_obstacle()]), camera=KNOCK)
    frame = world.render_camera()
    before = pose_error(frame.view, frame.true_view)
    cal = calibrate(frame, world.known_boxes())
    mm, deg = pose_error(cal.view, frame.true_view)
    assert before[0] > 15 and before[1] > 2.5  # the knock is real
    assert cal.ok and cal.reason is None
    assert mm <= 2.0 and deg <= 0.3, (mm, deg)  # the bound on the median
    assert cal.rms_mm < 0.5 and cal.cup_points > 100 and cal.gutter_points > 100
    assert abs(cal.correction_mm - before[0]) < 2.0
    # every back-projection through the corrected view puts the target back where it is
    truth = world.state().target.position
    seen = perceive_frame(frame, ColorDetector(), world.cfg.task).target
    fixed = perceive_frame(dataclasses.replace(frame, view=cal.view), ColorDetector(),
                           world.cfg.task).target
    assert np.linalg.norm(seen.position - truth) > 0.01
    assert np.linalg.norm(fixed.position - truth) < 0.001


def test_an_unknocked_camera_is_left_where_it_is(world):
    world.load(make_scenario([beneath_obstacle()]))
    frame = world.render_camera()
    cal = calibrate(frame, world.known_boxes())
    assert cal.ok and cal.correction_mm < 0.05 and cal.correction_deg < 0.01


def test_the_cup_out_of_view_keeps_the_nominal_pose_and_says_why(world):
    low = make_scenario([beneath_obstacle()], start=(0.0, 0.0, 0.70))  # below the image
    world.load(low, camera=KNOCK)
    frame = world.render_camera()
    cal = calibrate(frame, world.known_boxes())
    assert not cal.ok and cal.reason == "cup_out_of_view" and cal.reason in FAILURES
    assert cal.view == frame.view  # the nominal view, untouched
    assert cal.record()["ok"] is False and cal.record()["reason"] == "cup_out_of_view"


def test_the_observer_calibrates_once_and_records_a_fallback():
    cfg = WorldConfig(perception=PerceptionConfig(calibrate="cup"))
    obs = CameraObserver()
    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle()])],
                               world_config=cfg, observer=obs)
    try:
        env.reset(seed=0)
        assert obs.calibration is not None and obs.calibration.ok
        first = obs.calibration
        env.step(np.zeros(5, dtype=np.float32))
        assert obs.calibration is first  # at the trial's start only (calibrate_every = 0)
        low = make_scenario([beneath_obstacle()], start=(0.0, 0.0, 0.70))
        env.reset(seed=1, options={"scenario": low})
        rec = obs.calibration_record()
        assert rec["ok"] is False and rec["reason"] == "cup_out_of_view"
        assert obs.frame.view == obs.frame.render_view  # back-projected through the nominal
    finally:
        env.close()


def test_calibrate_every_refits_and_a_failed_refit_keeps_the_last_good_view():
    cfg = WorldConfig(perception=PerceptionConfig(calibrate="cup", calibrate_every=2))
    obs = CameraObserver()
    env = StrawberryHarvestEnv(scenarios=[make_scenario([beneath_obstacle()])],
                               world_config=cfg, observer=obs)
    try:
        env.reset(seed=0)
        good = obs.view
        for _ in range(2):
            env.step(np.zeros(5, dtype=np.float32))
        assert obs.calibration_record()["refits"] == 1  # at step 2 (the reset's frame is 0)
        w = env.world  # the arm takes the cup down out of the image
        w.client.resetBasePositionAndOrientation(w.gripper.uid, [0.0, 0.0, 0.70], [0, 0, 0, 1])
        w.gripper.target_position = np.array([0.0, 0.0, 0.70])
        for _ in range(2):
            env.step(np.zeros(5, dtype=np.float32))
        rec = obs.calibration_record()
        assert rec["ok"] and rec["refits"] == 2 and rec["refits_failed"] == 1
        assert obs.view is not None and pose_error(obs.view, good)[0] < 0.01
    finally:
        env.close()


def test_calibrate_is_a_checked_world_key():
    assert WorldConfig.from_dict({"perception": {"calibrate": "cup"}}).perception.label() == "cup"
    assert PerceptionConfig("cup", 50).label() == "cup/every 50"
    with pytest.raises(ConfigError, match="perception.calibrate"):
        WorldConfig.from_dict({"perception": {"calibrate": "mirror"}})


@pytest.mark.parametrize("args, message", [
    (["--calibrate", "cup", "--perception", "state"], "needs --perception camera"),
    (["--calibrate", "mirror", "--perception", "camera"], "unknown --calibrate 'mirror'"),
])
def test_a_bad_calibrate_is_one_line_exit_2(args, message, tmp_path):
    r = CliRunner().invoke(app, ["eval", "--baseline", "direct", *args,
                                 "--db", f"sqlite:///{tmp_path / 'x.db'}"])
    assert r.exit_code == 2 and message in r.output and "Traceback" not in r.output
    assert not (tmp_path / "x.db").exists()  # refused before the database was opened


def test_eval_records_the_calibration_and_table1_names_it(tmp_path):
    suite = tmp_path / "one"
    write_scenario(make_scenario([beneath_obstacle()]), suite)
    url = f"sqlite:///{tmp_path / 'c.db'}"
    r = CliRunner().invoke(app, ["eval", "--baseline", "direct", "--suite", str(suite),
                                 "--trials", "1", "--perception", "camera", "--shift",
                                 "camera-pose", "--calibrate", "cup", "--db", url])
    assert r.exit_code == 0, r.output
    assert "calibration: 1 trials, 1 fitted" in r.output
    store = Store(url)
    (ev,) = store.list_evaluations()
    assert ev.calibrate == "cup" and ev.world_config["perception"]["calibrate"] == "cup"
    rec = json.loads(store.trials_frame()["calibration"].item())
    assert rec["ok"] and rec["rms_mm"] < 1.0 and rec["correction_mm"] > 1.0
    rows = table1(store.trials_frame())
    assert set(rows["calibrate"]) == {"cup"}
    assert method_label(rows.iloc[0]) == "direct [calibrate cup]"
    assert set(rows["world"]) == {"default"}  # the calibration is its own key, not a world


# ---------------------------------------------------------------------------- what the cup hides
CUP = Cup.of((0.0, 0.0, 0.90), (0.0, 0.0, 1.0), GripperConfig())


def test_a_fruit_in_the_cup_stays_where_the_wall_carried_it():
    before = Cup.of((0.0, 0.0, 0.88), (0.0, 0.0, 1.0), GripperConfig())
    inside = np.array([0.005, 0.0, 0.89])
    assert np.allclose(in_cup(inside, 0.011, CUP, before), inside)  # where it was
    moved = Cup.of((0.015, 0.0, 0.90), (0.0, 0.0, 1.0), GripperConfig())
    carried = in_cup(np.array([-0.008, 0.0, 0.89]), 0.011, moved, before)
    assert carried is not None and np.isclose(np.linalg.norm(carried[:2] - [0.015, 0.0]),
                                              0.024 - 0.011)  # against the wall
    # a fruit the cup has come at from the side was pushed aside, not swallowed
    side = Cup.of((0.06, 0.0, 0.90), (0.0, 0.0, 1.0), GripperConfig())
    assert in_cup(np.array([0.0, 0.0, 0.90]), 0.011, CUP, side) is None
    assert in_cup(np.array([0.0, 0.0, 0.95]), 0.011, CUP, before) is None  # above the rim


def test_a_fruit_where_the_wall_now_stands_was_pushed_out_of_its_way():
    out = pushed_by_cup(np.array([0.025, 0.0, 0.90]), 0.011, CUP)
    assert np.allclose(out, [0.030 + 0.011, 0.0, 0.90])
    assert pushed_by_cup(np.array([0.06, 0.0, 0.90]), 0.011, CUP) is None
