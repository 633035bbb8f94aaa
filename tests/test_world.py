"""A run records its whole world: the `[world]` table of its config is stored beside its
TrainConfig, every method trains in it, a resume and an evaluation of the run use it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.config import WorldConfig
from vgpa_cli.db.store import Store
from vgpa_cli.training.methods import run_settings
from vgpa_cli.training.runner import resume_run, start_run
from test_hac import interrupt_at  # tests/ is on sys.path under pytest

ROOT = Path(__file__).resolve().parents[1]
# a world nobody would train in, but one whose effect is unmistakable: a cup anywhere within
# 1 m of the target has captured it, so every trial is harvested at its first step
EASY = """
[train]
epochs = 2
observer = "state"
scenarios = "{scenarios}"

[world.task]
capture_distance = 1.0
push_offset = "lateral"
"""


@pytest.fixture()
def easy(tmp_path):
    f = tmp_path / "easy.toml"
    f.write_text(EASY.format(scenarios=ROOT / "scenarios" / "train"))
    return f


@pytest.mark.parametrize("method", ["vgpa", "hac", "flat"])
def test_every_method_trains_and_resumes_in_the_runs_world(method, easy, tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'w.db'}")
    cfg, world = run_settings(method, "smoke", easy)
    assert world.task.capture_distance == 1.0 and world.task.push_offset == "lateral"
    with pytest.raises(KeyboardInterrupt):  # killed in epoch 2; the resume rebuilds the world
        start_run(cfg, store, tmp_path / "runs", world=world, hooks=interrupt_at(4))
    (run,) = store.list_runs()
    assert WorldConfig.from_dict(run.world_config) == world
    assert (Path(run.run_dir) / "world.json").is_file()
    resume_run(run.id, store)
    episodes = store.episodes_frame(run.id)
    assert len(episodes) == 6
    assert (episodes["steps"] == 1).all() and (episodes["success"] == 1).all()


def test_eval_of_a_run_uses_its_world_unless_told_otherwise(easy, tmp_path):
    suite = tmp_path / "s"
    suite.mkdir()
    for sid in ("test-slight-000", "test-dense-000"):
        shutil.copy(ROOT / "scenarios" / "test" / f"{sid}.json", suite)
    db = f"sqlite:///{tmp_path / 'w.db'}"
    store = Store(db)
    cfg, world = run_settings('vgpa', 'smoke', easy, run={"epochs": 1})
    rid = start_run(cfg, store, tmp_path / "runs", world=world)
    other = tmp_path / "other.toml"
    other.write_text("[world.task]\ncapture_distance = 0.002\n")
    for extra in ([], ["--world", "default"], ["--world", str(other)]):
        r = CliRunner().invoke(app, ["eval", "--run", str(rid), "--suite", str(suite),
                                     "--trials", "1", "--db", db, *extra])
        assert r.exit_code == 0, r.output
    own, default, tight = store.list_evaluations()
    assert WorldConfig.from_dict(own.world_config) == world
    assert WorldConfig.from_dict(default.world_config) == WorldConfig()
    assert WorldConfig.from_dict(tight.world_config).task.capture_distance == 0.002
    trials = store.trials_frame()
    steps = trials.groupby("evaluation_id")["steps"].max()
    assert steps[own.id] == 1 and steps[default.id] > 1
    r = CliRunner().invoke(app, ["runs", "show", str(rid), "--db", db])
    assert "world: task.capture_distance = 1.0, task.push_offset = 'lateral'" in r.output
    # Table I keeps the three worlds apart
    r = CliRunner().invoke(app, ["report", "--db", db, "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0 and "| world |" in (tmp_path / "rep" / "table1.md").read_text()


def test_a_bad_world_field_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[world.task]\ncapture_radius = 0.01\n")
    for args in (["train", "--preset", "smoke", "--config", str(bad)],
                 ["eval", "--baseline", "direct", "--world", str(bad)]):
        r = CliRunner().invoke(app, [*args, "--db", f"sqlite:///{tmp_path / 'x.db'}"])
        lines = r.output.strip().splitlines()
        assert r.exit_code == 2 and len(lines) == 1, r.output
        assert "unknown field 'world.task.capture_radius'" in lines[0]
