"""Issue 25: three splits, and a held-out guard that goes by content, not by the file's label.

A test scene copied into another folder under a training name, label, level and seed is
still the held-out scene: training, DAgger's labels, behaviour cloning's demonstrations and
the push bench's choices all refuse it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.io import load_scenario, load_suite, write_scenario
from vgpa_cli.suites import held_out, refuse_held_out, scene_hash

ROOT = Path(__file__).resolve().parents[1] / "scenarios"


def relabelled(sid: str = "test-dense-004"):
    """A held-out scene disguised as a training one: new id, label, level and seed."""
    s = load_scenario(ROOT / "test" / f"{sid}.json")
    return dataclasses.replace(s, id="train-slight-777", suite="train", level="slight",
                               seed=12345, certificate=None)


def disguised_suite(tmp_path: Path, n_train: int = 3) -> Path:
    folder = tmp_path / "train"
    folder.mkdir(parents=True)
    for s in load_suite(ROOT / "train")[:n_train]:
        write_scenario(s, folder)
    write_scenario(relabelled(), folder)
    return folder


def test_the_content_hash_ignores_names_and_sees_physics():
    s = relabelled()
    original = load_scenario(ROOT / "test" / "test-dense-004.json")
    assert scene_hash(s) == scene_hash(original)
    moved = dataclasses.replace(s, target=dataclasses.replace(
        s.target, diameter=s.target.diameter + 0.001))
    assert scene_hash(moved) != scene_hash(s)
    assert held_out([s]) == [s] and held_out([moved]) == []
    assert held_out(load_suite(ROOT / "val")) == [] and held_out(load_suite(ROOT / "train")) == []


def test_training_refuses_a_relabelled_test_scene(tmp_path):
    folder = disguised_suite(tmp_path)
    db = f"sqlite:///{tmp_path / 'v.db'}"
    r = CliRunner().invoke(app, ["train", "--preset", "smoke", "--scenarios", str(folder),
                                 "--db", db, "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert line.startswith("error:") and "train-slight-777" in line and "test-dense-004" in line
    assert not (tmp_path / "runs").exists()


def test_expert_labels_and_demonstrations_refuse_it():
    from vgpa_cli.methods.imitation.bc import LabelSet
    from vgpa_cli.evaluation.demos import record_demos

    obs = {k: np.zeros(3, np.float32) for k in ("observation", "achieved_goal", "desired_goal")}
    labels = LabelSet()
    ok = load_suite(ROOT / "train")[0]
    labels.add(ok, obs, np.zeros(5), np.zeros(5), obs, -1.0, False)
    with pytest.raises(VgpaError, match="test-dense-004"):  # DAgger's labels, BC's data
        labels.add(relabelled(), obs, np.zeros(5), np.zeros(5), obs, -1.0, False)
    assert len(labels) == 1
    with pytest.raises(VgpaError, match="held-out"):  # `vgpa demos`
        record_demos([ok, relabelled()], ["scripted-push"], 1, env=None)


def test_the_push_bench_chooses_on_val_and_refuses_held_out_content(tmp_path):
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.training.config import preset_config
    from vgpa_cli.methods.imitation.push_arms import Bench

    cfg = preset_config("smoke")
    bench = Bench.make(cfg, WorldConfig(), log=lambda *_: None)
    try:
        assert {s.suite for s in bench.val} == {"val"}  # its choices: the validation split
        assert not {scene_hash(s) for s in bench.val} & {scene_hash(s) for s in bench.scenes}
    finally:
        bench.env.close()
    # a validation folder holding a disguised test scene is refused, as training is
    val = tmp_path / "val"
    val.mkdir()
    write_scenario(dataclasses.replace(relabelled(), id="val-slight-777", suite="val"), val)
    with pytest.raises(VgpaError, match="held-out"):
        Bench.make(cfg.replace(val_scenarios=str(val)), WorldConfig(), log=lambda *_: None)
    with pytest.raises(VgpaError, match="held-out"):
        Bench.make(cfg.replace(scenarios=str(disguised_suite(tmp_path / "t"))), WorldConfig(),
                   log=lambda *_: None)


def test_a_validation_split_sharing_training_scenes_is_refused(tmp_path):
    from vgpa_cli.training.build import pick_scenarios, validation_scenarios
    from vgpa_cli.training.config import preset_config

    val = tmp_path / "val"
    val.mkdir()
    for s in load_suite(ROOT / "train")[:3]:
        write_scenario(s, val)
    cfg = preset_config("smoke", val_scenarios=str(val))
    with pytest.raises(VgpaError, match="disjoint"):
        validation_scenarios(cfg, pick_scenarios(cfg.scenarios, cfg.n_scenarios))


def test_another_manifest_can_be_named(tmp_path, monkeypatch):
    """A suite generated elsewhere: its manifest's held-out scenes are refused too."""
    other = load_suite(ROOT / "val")[0]
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"content": {"test": {"x": scene_hash(other)}}}))
    refuse_held_out([other], "training")  # unknown as held-out: allowed
    monkeypatch.setenv("VGPA_HELD_OUT", str(manifest))
    with pytest.raises(VgpaError, match="held-out"):
        refuse_held_out([other], "training")
