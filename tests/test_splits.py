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
    nudged = dataclasses.replace(s, target=dataclasses.replace(
        s.target, diameter=s.target.diameter + 1e-6))
    moved = dataclasses.replace(s, target=dataclasses.replace(
        s.target, diameter=s.target.diameter + 0.005))
    assert scene_hash(nudged) != scene_hash(s)  # a micrometre is another hash …
    assert held_out([s]) == [s] and held_out([nudged]) == [nudged]  # … but the same scene
    assert held_out([moved]) == []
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
    from vgpa_cli.methods.imitation.bench import Bench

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
        Bench.make(cfg.replace(run={"val_scenarios": str(val)}), WorldConfig(), log=lambda *_: None)
    with pytest.raises(VgpaError, match="held-out"):
        Bench.make(cfg.replace(run={"scenarios": str(disguised_suite(tmp_path / 't'))}), WorldConfig(),
                   log=lambda *_: None)


def test_a_validation_split_sharing_training_scenes_is_refused(tmp_path):
    from vgpa_cli.training.build import pick_scenarios, validation_scenarios
    from vgpa_cli.training.config import preset_config

    val = tmp_path / "val"
    val.mkdir()
    for s in load_suite(ROOT / "train")[:3]:
        write_scenario(s, val)
    cfg = preset_config('smoke', run={"val_scenarios": str(val)})
    with pytest.raises(VgpaError, match="disjoint"):
        validation_scenarios(cfg, pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios))


def test_another_manifest_can_be_named(tmp_path, monkeypatch):
    """A suite generated elsewhere: its manifest's held-out scenes are refused too."""
    other = load_suite(ROOT / "val")[0]
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"content": {"test": {"x": scene_hash(other)}}}))
    refuse_held_out([other], "training")  # unknown as held-out: allowed
    monkeypatch.setenv("VGPA_HELD_OUT", str(manifest))
    with pytest.raises(VgpaError, match="held-out"):
        refuse_held_out([other], "training")


# -- issue 31: the guard travels with the package, and sees near duplicates ---------------

@pytest.fixture()
def elsewhere(tmp_path, monkeypatch):
    """Run from a folder with no `scenarios/` and no manifest in sight: only the package's
    own held-out scenes can guard."""
    import vgpa_cli.suites as suites

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.delenv("VGPA_HELD_OUT", raising=False)
    monkeypatch.setattr(suites, "_KNOWN_MANIFESTS", set())  # none read earlier this process
    return tmp_path


def lone_copy(tmp_path: Path, sid: str = "test-dense-004") -> Path:
    """The committed test scene `sid`, relabelled `train` under a new id, alone in a fresh
    folder with no manifest beside it."""
    doc = json.loads((ROOT / "test" / f"{sid}.json").read_text())
    doc.update(id="train-dense-777", suite="train")
    doc.pop("certificate")
    folder = tmp_path / "copied" / "train"
    folder.mkdir(parents=True)
    (folder / "train-dense-777.json").write_text(json.dumps(doc, indent=2))
    assert not list(folder.parent.rglob("manifest.json"))
    return folder


def test_from_another_folder_a_relabelled_test_scene_is_refused(elsewhere):
    from vgpa_cli.suites import check_training_suite

    folder = lone_copy(elsewhere)
    scenes = load_suite(folder)
    with pytest.raises(VgpaError, match="train-dense-777.*test-dense-004"):
        refuse_held_out(scenes, "training")
    with pytest.raises(VgpaError, match="test-dense-004"):
        check_training_suite(scenes, folder)


def test_from_another_folder_training_on_it_exits_2_naming_the_scene(elsewhere):
    folder = lone_copy(elsewhere)
    r = CliRunner().invoke(app, ["train", "--preset", "smoke", "--scenarios", str(folder),
                                 "--db", f"sqlite:///{elsewhere / 'v.db'}",
                                 "--runs-dir", str(elsewhere / "runs")])
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert "\n" not in line and line.startswith("error:")
    assert "train-dense-777" in line and "test-dense-004" in line
    assert not (elsewhere / "runs").exists()


def _moved(s, obstacle: int = 0, dx: float = 0.0, **fields):
    o = s.obstacles[obstacle]
    o = dataclasses.replace(o, attach=(o.attach[0] + dx, *o.attach[1:]), **fields)
    return dataclasses.replace(s, obstacles=(*s.obstacles[:obstacle], o,
                                             *s.obstacles[obstacle + 1:]))


@pytest.mark.parametrize("change", [
    lambda s: _moved(s, dx=0.0005),  # one obstacle 0.5 mm aside
    lambda s: _moved(s, obstacle=2, peduncle_length=s.obstacles[2].peduncle_length - 0.0008),
    lambda s: _moved(s, diameter=s.obstacles[0].diameter + 0.0005),
    lambda s: _moved(s, mass=s.obstacles[0].mass + 0.001, color=(0.9, 0.9, 0.8)),  # 1 g heavier
    lambda s: dataclasses.replace(s, obstacles=s.obstacles[::-1]),  # the same set, reordered
    lambda s: dataclasses.replace(s, gripper_start=dataclasses.replace(
        s.gripper_start, position=tuple(v + 0.0007 for v in s.gripper_start.position),
        roll=0.01)),  # 0.7 mm and 0.57°
], ids=["obstacle-0.5mm", "stem-0.8mm", "size-0.5mm", "mass-1g", "reordered", "start"])
def test_a_scene_within_1mm_and_1deg_of_a_test_scene_is_refused(elsewhere, change):
    s = change(relabelled())
    assert scene_hash(s) != scene_hash(relabelled()) or s.obstacles != relabelled().obstacles
    with pytest.raises(VgpaError, match="within 1 mm / 1° of held-out scene test-dense-004"):
        refuse_held_out([s], "training")


@pytest.mark.parametrize("change", [
    lambda s: _moved(s, dx=0.005),  # one obstacle 5 mm aside
    lambda s: _moved(s, diameter=s.obstacles[0].diameter + 0.002),
    lambda s: dataclasses.replace(s, obstacles=s.obstacles[:-1]),  # one obstacle fewer
    lambda s: dataclasses.replace(s, gripper_start=dataclasses.replace(
        s.gripper_start, pitch=0.03)),  # 1.7°
], ids=["obstacle-5mm", "size-2mm", "fewer", "pitch-1.7deg"])
def test_a_scene_further_than_that_is_accepted(elsewhere, change):
    refuse_held_out([change(relabelled())], "training")


# -- issue 37: the guard, airtight -----------------------------------------------------------

def _translated(s, d):
    """The whole scene `s` moved by `d` (m): every attach point and the gripper's start."""
    def move(p):
        return tuple(v + dv for v, dv in zip(p, d))
    return dataclasses.replace(
        s, target=dataclasses.replace(s.target, attach=move(s.target.attach)),
        obstacles=tuple(dataclasses.replace(o, attach=move(o.attach)) for o in s.obstacles),
        gripper_start=dataclasses.replace(s.gripper_start,
                                          position=move(s.gripper_start.position)))


def _with_extra(s, offset, diameter: float = 0.022):
    """`s` with one more obstacle hanging `offset` (m) from its target's attach point."""
    extra = dataclasses.replace(s.obstacles[0], diameter=diameter, placement="side",
                                attach=tuple(v + dv for v, dv in zip(s.target.attach, offset)))
    return dataclasses.replace(s, obstacles=(*s.obstacles, extra))


@pytest.mark.parametrize("change", [
    lambda s: _with_extra(s, (0.42, 0.0, 0.0)),  # the hole of issue 37: 42 cm along the gutter
    lambda s: _with_extra(s, (0.0, 0.03, 0.0)),  # one more right beside the target
    lambda s: _with_extra(_with_extra(s, (-0.3, 0.1, 0.0)), (0.25, -0.2, 0.0)),
    lambda s: _translated(s, (0.0015, 0.0, 0.0)),  # the other hole: the whole scene 1.5 mm aside
    lambda s: _translated(s, (0.0015, -0.0015, 0.0015)),
    lambda s: _translated(s, (0.2, 0.05, 0.0)),  # the same cluster 20 cm down the gutter
    lambda s: _translated(_with_extra(s, (0.42, 0.0, 0.0)), (0.0015, 0.0, 0.0)),  # both
    lambda s: _moved(_translated(s, (0.0015, 0.0, 0.0)), dx=0.0009),  # and one more 0.9 mm
], ids=["extra-42cm", "extra-3cm", "two-extra", "moved-1.5mm", "moved-diagonal",
        "moved-20cm", "extra-and-moved", "moved-and-nudged"])
def test_a_test_scene_moved_or_with_more_obstacles_is_refused(elsewhere, change):
    s = change(relabelled())
    assert scene_hash(s) != scene_hash(relabelled())
    with pytest.raises(VgpaError, match="within 1 mm / 1° of held-out scene test-dense-004"):
        refuse_held_out([s], "training")


@pytest.mark.parametrize("change", [
    lambda s: _moved(_translated(s, (0.0015, 0.0, 0.0)), dx=-0.0025),  # one fruit moved apart
    lambda s: _translated(dataclasses.replace(s, obstacles=s.obstacles[:-1]), (0.0015, 0, 0)),
    lambda s: _with_extra(dataclasses.replace(s, obstacles=s.obstacles[1:]), (0.42, 0, 0)),
    lambda s: dataclasses.replace(_translated(s, (0.01, 0.0, 0.0)), target=s.target),
    lambda s: _translated(dataclasses.replace(s, gripper_start=dataclasses.replace(
        s.gripper_start, position=(s.gripper_start.position[0] + 0.003,
                                   *s.gripper_start.position[1:]))), (0.0015, 0.0, 0.0)),
], ids=["moved-one-fruit-2.5mm-apart", "moved-one-fewer", "one-swapped-for-a-far-one",
        "target-left-behind-1cm", "start-3mm-off"])
def test_a_scene_that_is_not_one_translation_of_a_test_scene_is_accepted(elsewhere, change):
    """The rule moves the scene as a whole: each fruit may not take its own shift, and every
    held-out obstacle must be there."""
    refuse_held_out([change(relabelled())], "training")


def test_no_train_or_val_scene_of_the_suites_or_the_ladder_is_near_a_test_scene(elsewhere):
    from vgpa_cli.suites import near_held_out

    scenes = [s for split in ("train", "val") for s in load_suite(ROOT / split)]
    scenes += [s for rung in sorted(p for p in (ROOT / "ladder").iterdir() if p.is_dir())
               for split in ("train", "val") if (rung / split).is_dir()
               for s in load_suite(rung / split)]
    assert len(scenes) > 250
    assert near_held_out(scenes) == [None] * len(scenes)
    test = load_suite(ROOT / "test")  # and the rule does see each test scene itself
    assert near_held_out(test) == [s.id for s in test]


def test_train_and_val_are_accepted_from_another_folder(elsewhere):
    train, val = load_suite(ROOT / "train"), load_suite(ROOT / "val")
    assert len(val) == 150
    refuse_held_out(train + val, "training")


def test_the_packaged_held_out_scenes_are_the_committed_test_split():
    """What `vgpa scenarios gen --out scenarios --seed 0 --package-held-out` writes, and
    shipped with the wheel."""
    import fnmatch
    import tomllib

    from vgpa_cli.suites import held_out_data_path, held_out_document

    test = load_suite(ROOT / "test")
    doc = json.loads(held_out_data_path().read_text())
    assert {sid: d["hash"] for sid, d in doc["scenes"].items()} == {
        s.id: scene_hash(s) for s in test}
    assert doc == held_out_document(test)
    pyproject = tomllib.loads((ROOT.parent / "pyproject.toml").read_text())
    globs = pyproject["tool"]["setuptools"]["package-data"]["vgpa_cli"]
    assert any(fnmatch.fnmatch("data/held_out.json", g) for g in globs)


def test_the_near_rule_is_fast():
    """Every training, bench and DAgger start checks its scenes (and DAgger every label)."""
    import time

    scenes = load_suite(ROOT / "train") + load_suite(ROOT / "val")
    held_out(scenes)
    t = time.perf_counter()
    for _ in range(10):
        held_out(scenes)
    assert (time.perf_counter() - t) / 10 < 0.1
