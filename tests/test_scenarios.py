"""The scenario generator, the schema and the `vgpa scenarios` commands."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.errors import ScenarioError
from vgpa_cli.perception.roi import obstacles_in_roi
from vgpa_cli.scenarios.io import load_scenario, load_suite

runner = CliRunner()


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("suites")
    # --no-certify: the generator's own contracts (the oracle's certification of a draw is
    # tested in test_oracle.py on small suites; 160 certified scenes cost half a minute)
    res = runner.invoke(app, ["scenarios", "gen", "--out", str(out), "--seed", "5",
                              "--no-certify"])
    assert res.exit_code == 0, res.output
    # uncertified: no oracle counts, but each split's content for the held-out guard
    assert set(json.loads((out / "manifest.json").read_text())) == {"content"}
    return out


def test_gen_writes_the_three_splits(generated):
    train, val, test = (load_suite(generated / n) for n in ("train", "val", "test"))
    assert len(train) == 100 and len(val) == 150 and len(test) == 60
    assert all(n >= 25 for n in Counter(s.level for s in train).values())
    assert Counter(s.level for s in val) == {"slight": 50, "moderate": 50, "dense": 50}
    assert Counter(s.level for s in test) == {"slight": 20, "moderate": 20, "dense": 20}
    assert_disjoint(train, test)
    assert_disjoint(val, test, "val")
    assert_disjoint(train, val, "train", "val")
    content = json.loads((generated / "manifest.json").read_text())["content"]
    assert {n: len(v) for n, v in content.items()} == {"train": 100, "val": 150, "test": 60}
    for f in (generated / "test").glob("*.json"):
        doc = json.loads(f.read_text())
        assert doc["id"] == f.stem and doc["level"] in ("slight", "moderate", "dense")


def scene_content(s):
    """What a scene is, without its name: ids differ by prefix ("train-", "test-") whatever
    the scenes are, so comparing ids could never find a shared scene."""
    doc = s.to_json()
    return json.dumps({k: v for k, v in doc.items() if k not in ("id", "suite")},
                      sort_keys=True)


def assert_disjoint(train, test, a="train", b="test"):
    """No scene of one split (its content — also as the guard hashes it, without its level
    and seed — or its seed) is in the other, and each says which split it is."""
    from vgpa_cli.suites import scene_hash

    assert {s.suite for s in train} == {a} and {s.suite for s in test} == {b}
    assert not {scene_content(s) for s in train} & {scene_content(s) for s in test}
    assert not {scene_hash(s) for s in train} & {scene_hash(s) for s in test}
    assert not {s.seed for s in train} & {s.seed for s in test}


def test_disjointness_check_finds_a_held_out_scene_under_another_name(suites):
    import dataclasses

    train, test = suites["train"], suites["test"]
    assert_disjoint(train, test)
    leaked = dataclasses.replace(test[7], id="train-slight-999", suite="train")
    with pytest.raises(AssertionError):
        assert_disjoint([*train, leaked], test)


def test_shipped_suites_are_disjoint():
    from pathlib import Path

    from vgpa_cli.suites import scene_hash

    root = Path(__file__).resolve().parents[1] / "scenarios"
    train, val, test = (load_suite(root / n) for n in ("train", "val", "test"))
    assert_disjoint(train, test)
    assert_disjoint(val, test, "val")
    assert_disjoint(train, val, "train", "val")
    # the committed manifest lists exactly the committed scenes' content
    content = json.loads((root / "manifest.json").read_text())["content"]
    for name, scenes in (("train", train), ("val", val), ("test", test)):
        assert content[name] == {s.id: scene_hash(s) for s in scenes}


def test_val_grew_by_continuing_its_stream():
    """Issue 31: val's 150 scenes begin with the 30 it had (each level's first 10), byte for
    byte, so what was measured on them is a subset and per-epoch validation is unchanged."""
    from vgpa_cli.scenarios.generator import GeneratorConfig, generate_suite
    from vgpa_cli.scenarios.io import dumps

    assert GeneratorConfig().blocks()["val"] == (30, 120)
    grown = {s.id: s for s in generate_suite(0, "val", (30, 120))}
    before = generate_suite(0, "val", 30)
    assert len(grown) == 150 and all(dumps(grown[s.id]) == dumps(s) for s in before)
    assert {s.id for s in before} == {f"val-{lvl}-{k:03d}" for lvl in ("slight", "moderate",
                                                                        "dense")
                                      for k in range(10)}


def test_gen_leaves_the_package_s_held_out_scenes_alone(generated, tmp_path, monkeypatch):
    """A suite generated to try settings does not replace the package's held-out scenes; only
    --package-held-out does, with its test split's scenes."""
    import vgpa_cli.cli.scenarios as cli
    from vgpa_cli.suites import held_out_data_path, held_out_document

    shipped = held_out_data_path().read_bytes()
    res = runner.invoke(app, ["scenarios", "gen", "--out", str(tmp_path / "a"), "--seed", "5",
                              "--no-certify"])
    assert res.exit_code == 0 and "not the package's held-out split" in " ".join(res.output.split())
    assert held_out_data_path().read_bytes() == shipped
    target = tmp_path / "pkg" / "held_out.json"
    monkeypatch.setattr(cli, "held_out_data_path", lambda: target)
    res = runner.invoke(app, ["scenarios", "gen", "--out", str(tmp_path / "b"), "--seed", "5",
                              "--no-certify", "--package-held-out"])
    assert res.exit_code == 0, res.output
    assert json.loads(target.read_text()) == held_out_document(load_suite(tmp_path / "b" / "test"))
    assert held_out_data_path().read_bytes() == shipped


def test_same_seed_writes_byte_identical_files(generated, tmp_path):
    res = runner.invoke(app, ["scenarios", "gen", "--out", str(tmp_path), "--seed", "5",
                              "--no-certify"])
    assert res.exit_code == 0
    for sub in ("train", "val", "test"):
        a = sorted((generated / sub).glob("*.json"))
        b = sorted((tmp_path / sub).glob("*.json"))
        assert [x.name for x in a] == [x.name for x in b]
        assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b))
    other = tmp_path / "other"
    runner.invoke(app, ["scenarios", "gen", "--out", str(other), "--seed", "6", "--no-certify"])
    assert (other / "test" / "test-dense-000.json").read_bytes() != (
        generated / "test" / "test-dense-000.json").read_bytes()


def test_levels_follow_the_paper(suites):
    from vgpa_cli.config import TaskConfig

    task = TaskConfig()
    for s in suites["train"] + suites["test"]:
        kinds = Counter(o.placement for o in s.obstacles)
        if s.level == "slight":
            assert len(s.obstacles) == 1 and set(kinds) <= {"side", "beneath"}
        elif s.level == "moderate":
            assert kinds == {"beneath": 1, "side": 1}
        else:
            assert 3 <= len(s.obstacles) <= 5 and kinds["beneath"] >= 1
            xs = [o.rest_position[0] - s.target.rest_position[0] for o in s.obstacles
                  if o.placement == "side"]
            assert min(xs) < 0 < max(xs), "dense has lateral obstacles on both sides"
        # every obstacle is in the way: the vision-guided option starts as push
        assert obstacles_in_roi(s.target.rest_position,
                                [o.rest_position for o in s.obstacles], task)
        # nobody starts touching, every stem in range
        fr = s.fruits
        for i in range(len(fr)):
            assert 0.06 - 1e-9 <= fr[i].peduncle_length <= 0.12 + 1e-9
            for j in range(i + 1, len(fr)):
                d = np.linalg.norm(np.subtract(fr[i].rest_position, fr[j].rest_position))
                assert d >= fr[i].radius + fr[j].radius


def test_list_prints_a_table(generated):
    res = runner.invoke(app, ["scenarios", "list", str(generated / "test")])
    assert res.exit_code == 0
    assert "test-dense-019" in res.output and "obstacles" in res.output


def test_show_writes_a_png(generated, tmp_path):
    out = tmp_path / "scene.png"
    res = runner.invoke(app, ["scenarios", "show",
                              str(generated / "test" / "test-moderate-003.json"), "--png",
                              str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["target"].pop("mass"), "target.mass"),
    (lambda d: d["obstacles"][0].__setitem__("diameter", "big"), "obstacles[0].diameter"),
    (lambda d: d.__setitem__("level", "extreme"), "level"),
    (lambda d: d["gripper_start"].__setitem__("position", [0, 1]), "gripper_start.position"),
    (lambda d: d.__setitem__("colour", 1), "(top level)"),
])
def test_malformed_scenario_names_file_and_field(generated, tmp_path, mutate, field):
    doc = json.loads((generated / "test" / "test-dense-000.json").read_text())
    mutate(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ScenarioError) as e:
        load_scenario(bad)
    assert str(bad) in str(e.value) and field in str(e.value)
    res = runner.invoke(app, ["scenarios", "show", str(bad), "--png", str(tmp_path / "x.png")])
    assert res.exit_code == 2
    assert res.output.count("\n") == 1 and "Traceback" not in res.output
    assert field in res.output


def test_missing_and_non_json_files_are_one_line_errors(tmp_path):
    res = runner.invoke(app, ["scenarios", "show", str(tmp_path / "nope.json"), "--png", "x.png"])
    assert res.exit_code == 2 and "no such scenario file" in res.output
    junk = tmp_path / "junk.json"
    junk.write_text("{ not json")
    res = runner.invoke(app, ["scenarios", "show", str(junk), "--png", "x.png"])
    assert res.exit_code == 2 and "not valid JSON" in res.output
    res = runner.invoke(app, ["scenarios", "list", str(tmp_path / "empty")])
    assert res.exit_code == 2 and res.output.startswith("error:")


def test_every_command_has_help_with_an_example():
    for cmd in (["scenarios", "gen"], ["scenarios", "list"], ["scenarios", "show"],
                ["scenarios", "certify"], ["demos"]):
        res = runner.invoke(app, [*cmd, "--help"])
        assert res.exit_code == 0 and "Example" in res.output
