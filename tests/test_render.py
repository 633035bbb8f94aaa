"""`vgpa render`: an episode GIF is the evaluation's own trial, frame by frame."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image
from typer.testing import CliRunner

from vgpa_cli.teachers.baselines import make_baseline
from vgpa_cli.cli.app import app
from vgpa_cli.db import Store
from vgpa_cli.evaluation.perception import make_env
from vgpa_cli.evaluation.protocol import run_trial
from vgpa_cli.reports.episode_gif import CAPTION_PX, HOLD_LAST_S, record_episode_gif
from vgpa_cli.scenarios.io import load_scenario

SCENE = Path("scenarios/test/test-moderate-000.json")


def test_gif_shows_the_evaluation_trial_unchanged(tmp_path):
    scen = load_scenario(SCENE)
    env = make_env([scen], "state")
    try:
        plain = run_trial(env, make_baseline("scripted-push"), scen, 1)
        gif = record_episode_gif(env, make_baseline("scripted-push"), scen, 1,
                                 tmp_path / "e.gif", "scripted-push", every=3, fps=5)
        again = run_trial(env, make_baseline("scripted-push"), scen, 1)
    finally:
        env.close()
    r = gif.result
    # rendering reads the simulator only: the trial runs exactly as without frames
    for res in (r, again):
        assert (res.success, res.failure_reason, res.steps) == (
            plain.success, plain.failure_reason, plain.steps)
        assert res.sim_time_s == pytest.approx(plain.sim_time_s)
    # frames: steps 0, 3, 6, … and the final step (with the outcome) if off the stride
    expected = len(range(0, r.steps + 1, 3)) + (0 if r.steps % 3 == 0 else 1)
    assert gif.frames == expected
    im = Image.open(gif.path)
    assert im.n_frames == expected
    w, h = env.cfg.camera.width, env.cfg.camera.height
    assert im.size == (2 * w, h + CAPTION_PX)
    assert im.info["duration"] == 200
    im.seek(expected - 1)
    assert im.info["duration"] == int(1000 * HOLD_LAST_S)


def test_render_cli_writes_a_gif(tmp_path):
    out = tmp_path / "d.gif"
    r = CliRunner().invoke(app, ["render", "--baseline", "direct", "--scenario", str(SCENE),
                                 "--every", "5", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.is_file() and Image.open(out).n_frames >= 2
    assert f"wrote {out}" in r.output.replace("\n", "")


@pytest.mark.parametrize("args, message", [
    (["--baseline", "direct", "--scenario", "/nonexistent/s.json"], "no such scenario file"),
    (["--run", "41", "--scenario", str(SCENE)], "unknown run id 41"),
    (["--baseline", "direct", "--scenario", str(SCENE), "--schedule", "vision"],
     "applies to the option hierarchy's runs"),
    (["--baseline", "teleport", "--scenario", str(SCENE)], "unknown baseline"),
    (["--run", "41", "--scenario", str(SCENE), "--schedule", "random"], "unknown schedule"),
])
def test_render_bad_input_is_one_line_exit_2(args, message, tmp_path):
    url = f"sqlite:///{tmp_path / 'x.db'}"
    Store(url)  # an existing, empty database: render --run only reads one
    r = CliRunner().invoke(app, ["render", *args, "--db", url,
                                 "--out", str(tmp_path / "x.gif")])
    assert r.exit_code == 2
    assert message in r.output
    assert "Traceback" not in r.output and r.output.count("error:") == 1
    assert not (tmp_path / "x.gif").exists()
