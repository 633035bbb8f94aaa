"""Issue 32: the learnability ladder's scenes, and the stand its first rung's fruit sits on.

Each rung is certified like the suites (a committed scene carries the oracle's certificate,
and the generator replays to the same bytes), its test split is refused by content from any
folder, and a fruit on a stand stays where the cup pushed it while one on a peduncle comes
back.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import make_scenario
from vgpa_cli.cli.app import app
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.io import dumps, load_scenario, load_suite
from vgpa_cli.scenarios.ladder import PAIRED, RUNGS, SPLITS, LadderConfig, iter_paired
from vgpa_cli.scenarios.model import FruitSpec
from vgpa_cli.sim.world import World
from vgpa_cli.suites import (
    LADDER_HELD_OUT_DATA,
    held_out_data_path,
    held_out_document,
    refuse_held_out,
    scene_hash,
)

ROOT = Path(__file__).resolve().parents[1] / "scenarios"
LADDER = ROOT / "ladder"
runner = CliRunner()


@pytest.fixture(scope="module")
def ladder():
    return {r: {s: load_suite(LADDER / r / s) for s in SPLITS} for r in RUNGS}


# -- the committed tree ---------------------------------------------------------------

def test_the_tree_has_every_rung_and_split_of_the_stated_size(ladder):
    cfg = LadderConfig()
    for r in PAIRED:
        assert {s: len(v) for s, v in ladder[r].items()} == cfg.counts()
        for split, scenes in ladder[r].items():
            assert all(s.suite == split and s.level == "slight" and len(s.obstacles) == 1
                       and s.obstacles[0].mount == r and s.obstacles[0].placement == "beneath"
                       for s in scenes)
    manifest = json.loads((LADDER / "manifest.json").read_text())
    assert manifest["rungs"] == list(RUNGS)
    assert manifest["sizes"] == {r: {s: len(v) for s, v in ladder[r].items()} for r in RUNGS}


def test_the_paired_rungs_differ_only_in_the_obstacle_s_mount(ladder):
    for split in SPLITS:
        for s, p in zip(ladder["stand"][split], ladder["peduncle"][split]):
            assert s.id.replace("stand", "peduncle") == p.id and s.seed == p.seed
            assert dataclasses.replace(s.obstacles[0], mount="peduncle") == p.obstacles[0]
            assert (s.target, s.gripper_start) == (p.target, p.gripper_start)
            assert scene_hash(s) != scene_hash(p)


def test_the_obstacle_is_in_the_grasp_s_way(ladder):
    """Beneath the target, nearer its axis than the 20 mm from which a rising wall deflects
    it (world.md), so direct picking swallows it."""
    lo, hi = LadderConfig().beneath_offset
    for s in (s for r in PAIRED for v in ladder[r].values() for s in v):
        t, o = np.array(s.target.rest_position), np.array(s.obstacles[0].rest_position)
        assert lo - 1e-6 <= np.hypot(*(o - t)[:2]) <= hi + 1e-6 and o[2] < t[2]


def test_every_paired_scene_carries_a_certificate_solved_at_every_start(ladder):
    for s in (s for r in PAIRED for v in ladder[r].values() for s in v):
        trials = s.certificate["trials"]
        assert [t["trial"] for t in trials] == [0, 1, 2] and all(t["solved"] for t in trials)


def test_the_level_rungs_are_the_committed_suites_levels_byte_for_byte():
    for level in RUNGS[2:]:
        for split in SPLITS:
            mine = sorted((LADDER / level / split).glob("*.json"))
            theirs = sorted((ROOT / split).glob(f"{split}-{level}-*.json"))
            assert [f.name for f in mine] == [f.name for f in theirs] and theirs
            assert all(a.read_bytes() == b.read_bytes() for a, b in zip(mine, theirs))


def test_regenerating_the_first_scenes_gives_the_same_bytes(ladder):
    """The generator replayed with the committed oracle's answers (a draw is solved iff it is
    in the tree, with its certificate; the oracle itself is checked below) writes the
    committed files' bytes."""
    committed = {scene_hash(s): s.certificate for r in PAIRED for v in ladder[r].values()
                 for s in v}
    fails = {"trials": [{"trial": 0, "solved": False, "plan": None, "rollouts": 1}]}
    for split in SPLITS:
        pairs = itertools.islice(iter_paired(0, split, certify=lambda s: committed.get(
            scene_hash(s), fails)), 3)
        for k, pair in enumerate(pairs):
            for r, s in pair.items():
                assert dumps(s) == (LADDER / r / split / f"{s.id}.json").read_text()
                assert s.id == f"{split}-{r}-{k:03d}"


def test_a_certificate_is_the_oracle_s(ladder):
    """One stand scene's first trial start, certified again by the oracle: the same plan
    (a push: direct picking swallows the obstacle) after the same number of rollouts."""
    from vgpa_cli.evaluation.certify import Certifier

    scenes = [s for s in ladder["stand"]["val"] if s.certificate["trials"][0]["rollouts"] > 1]
    s = min(scenes, key=lambda s: s.certificate["trials"][0]["rollouts"])
    certifier = Certifier(1)
    try:
        assert certifier(s)["trials"][0] == s.certificate["trials"][0]
    finally:
        certifier.close()


# -- the held-out guard ----------------------------------------------------------------

@pytest.fixture()
def elsewhere(tmp_path, monkeypatch):
    """A working folder with no scenarios/ and no manifest known: only the package's data
    can say which scenes are held out."""
    import vgpa_cli.suites as suites

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("VGPA_HELD_OUT", raising=False)
    monkeypatch.setattr(suites, "_KNOWN_MANIFESTS", set())
    return tmp_path


@pytest.mark.parametrize("rung", RUNGS)
def test_a_rung_s_test_scene_relabelled_and_copied_elsewhere_is_refused(elsewhere, rung):
    src = sorted((LADDER / rung / "test").glob("*.json"))[4]
    doc = json.loads(src.read_text())
    doc.update(id="train-mine-001", suite="train", seed=99)
    doc.pop("certificate")
    folder = elsewhere / "mine" / "train"
    folder.mkdir(parents=True)
    (folder / "train-mine-001.json").write_text(json.dumps(doc))
    copy = load_suite(folder)
    with pytest.raises(VgpaError, match=f"train-mine-001.*{src.stem}"):
        refuse_held_out(copy, "training")
    o = copy[0].obstacles[0]  # 0.5 mm aside is still that scene
    nudged = dataclasses.replace(copy[0], obstacles=(dataclasses.replace(
        o, attach=(o.attach[0] + 0.0005, *o.attach[1:])), *copy[0].obstacles[1:]))
    near = src.stem.replace("stand", "(stand|peduncle)").replace("-peduncle-", "-(stand|peduncle)-")
    # the near rule reads positions and sizes, not the mount: a paired scene's twin is as near
    with pytest.raises(VgpaError, match=f"within 1 mm / 1° of held-out scene {near}"):
        refuse_held_out([nudged], "training")


def test_every_rung_s_train_and_val_are_accepted(elsewhere, ladder):
    refuse_held_out([s for r in RUNGS for split in ("train", "val") for s in ladder[r][split]],
                    "training")


def test_the_packaged_ladder_scenes_are_the_committed_paired_test_splits(ladder):
    doc = json.loads(held_out_data_path(LADDER_HELD_OUT_DATA).read_text())
    tests = [s for r in PAIRED for s in ladder[r]["test"]]
    assert doc == held_out_document(tests, LADDER_HELD_OUT_DATA)


# -- the command -----------------------------------------------------------------------

def test_the_command_writes_the_tree_and_leaves_the_package_alone(tmp_path):
    shipped = held_out_data_path(LADDER_HELD_OUT_DATA).read_bytes()
    out = tmp_path / "ladder"
    res = runner.invoke(app, ["scenarios", "ladder", "--out", str(out), "--seed", "3",
                              "--suites", str(ROOT), "--no-certify"])
    assert res.exit_code == 0, res.output
    assert held_out_data_path(LADDER_HELD_OUT_DATA).read_bytes() == shipped
    for r in RUNGS:
        assert json.loads((out / r / "manifest.json").read_text())["content"].keys() == set(
            SPLITS)
    stand = load_suite(out / "stand" / "val")
    assert len(stand) == 30 and stand[0].certificate is None
    assert (out / "slight" / "test" / "test-slight-000.json").read_bytes() == (
        ROOT / "test" / "test-slight-000.json").read_bytes()
    assert dumps(stand[0]) != (LADDER / "stand" / "val" / "val-stand-000.json").read_text()


def test_a_bad_suites_folder_is_one_line_exit_2(tmp_path):
    res = runner.invoke(app, ["scenarios", "ladder", "--out", str(tmp_path / "l"),
                              "--suites", str(tmp_path / "none"), "--no-certify"])
    assert res.exit_code == 2
    assert res.output.strip().count("\n") == 0 and "--suites" in res.output


def test_help_has_an_example():
    res = runner.invoke(app, ["scenarios", "ladder", "--help"])
    assert res.exit_code == 0 and "Example: vgpa scenarios ladder" in res.output


# -- the stand ---------------------------------------------------------------------------

def _pushed(mount: str) -> tuple[np.ndarray, np.ndarray, World]:
    """An unripe fruit 8 cm from the target, on `mount`, pushed 30 mm along x by the cup's
    wall, the cup then withdrawn: (its displacement when the cup left it, one second later)."""
    fruit = FruitSpec(attach=(-0.08, 0.0, 1.0), peduncle_length=0.09, diameter=0.022,
                      mass=0.007, color=(0.5, 0.8, 0.3), placement="side", mount=mount)
    w = World()
    s = w.load(make_scenario([fruit], start=(-0.135, 0.0, 0.90)))
    rest = s.obstacles[0].position.copy()
    for _ in range(40):
        s = w.step([0.5, 0, 0, 0, 0])
        if s.obstacles[0].position[0] - rest[0] >= 0.030:
            break
    assert s.obstacles[0].position[0] - rest[0] >= 0.030, "the cup did not push the fruit"
    assert w.monitor.max_contact, "the push must come through contact"
    for _ in range(6):  # withdraw down and away
        s = w.step([-1, 0, -1, 0, 0])
    left = s.obstacles[0].position - rest
    t0 = s.sim_time
    while s.sim_time - t0 < 1.0:
        s = w.step([0, 0, 0, 0, 0])
    return left, s.obstacles[0].position - rest, w


def test_a_fruit_on_a_stand_stays_where_the_cup_pushed_it():
    left, later, w = _pushed("stand")
    try:
        assert np.linalg.norm(later) >= 0.8 * np.linalg.norm(left) >= 0.8 * 0.030
        assert np.all(np.isfinite(later)) and not w.monitor.nan
        assert w.outcome().reason is None  # no damage, nothing unstable
    finally:
        w.close()


def test_a_fruit_on_a_peduncle_comes_back():
    left, later, w = _pushed("peduncle")
    try:
        assert np.linalg.norm(later) < 0.2 * 0.030 and not w.monitor.nan
    finally:
        w.close()


def test_a_fruit_on_a_stand_at_rest_does_not_drift(ladder):
    w = World()
    try:
        s0 = w.load(ladder["stand"]["val"][0])
        s1 = w.settle(5.0)
        for a, b in zip(s0.fruits, s1.fruits):
            assert np.linalg.norm(b.position - a.position) < 1e-3
    finally:
        w.close()


def test_a_peduncle_fruit_s_file_is_what_it_was():
    """The default mount is not written: every committed suite's bytes and hashes stand."""
    s = load_scenario(ROOT / "test" / "test-slight-000.json")
    assert all(o.mount == "peduncle" for o in s.obstacles)
    assert "mount" not in dumps(s)
    stood = dataclasses.replace(s, obstacles=tuple(dataclasses.replace(o, mount="stand")
                                                   for o in s.obstacles))
    assert '"mount": "stand"' in dumps(stood) and scene_hash(stood) != scene_hash(s)
