"""Issue 14: what makes a result trustworthy — no test data in training, one method record,
suites known by their content, runs that record their world, a loop-free training package."""

from __future__ import annotations

import json
from importlib import resources


def test_shipped_noise_model_is_fitted_on_the_training_split_only():
    """The default `noisy` training observer uses this file: nothing measured on the held-out
    test scenes may be in it, and the file must say what it was fitted on."""
    doc = json.loads((resources.files("vgpa_cli") / "data" / "noise_model.json").read_text())
    source = doc["source"]
    assert source["split"] == "train"
    assert source["suites"] and all(not s.rstrip("/").endswith("test") for s in source["suites"])
    assert "training split only" in source["note"]


# ---------------------------------------------------------------------------- suites
import shutil  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from vgpa_cli.cli.app import app  # noqa: E402
from vgpa_cli.db.store import Store  # noqa: E402
from vgpa_cli.scenarios.io import load_suite  # noqa: E402
from vgpa_cli.suites import suite_hash  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRAIN, TEST = ROOT / "scenarios" / "train", ROOT / "scenarios" / "test"


def _copy(ids, dest: Path) -> Path:
    dest.mkdir(parents=True, exist_ok=True)
    for sid in ids:
        split = sid.split("-")[0]
        shutil.copy(ROOT / "scenarios" / split / f"{sid}.json", dest / f"{sid}.json")
    return dest


def test_a_suite_is_known_by_its_content_not_its_folder_or_certificate(tmp_path, monkeypatch):
    from vgpa_cli.scenarios.model import Scenario

    ids = ["test-slight-000", "test-dense-000"]
    a, b = _copy(ids, tmp_path / "a"), _copy(ids, tmp_path / "b")
    digest = suite_hash(load_suite(a))
    assert suite_hash(load_suite(b)) == digest == suite_hash(load_suite(b)[::-1])
    # a file written another way (indent, key order) is the same suite
    f = b / "test-dense-000.json"
    doc = json.loads(f.read_text())
    f.write_text(json.dumps(doc, indent=None, sort_keys=False))
    assert suite_hash(load_suite(b)) == digest
    # any number the world is built from makes it another suite
    doc["obstacles"][0]["diameter"] += 0.0005
    f.write_text(json.dumps(doc))
    assert suite_hash(load_suite(b)) != digest
    # certifying a scene (the oracle's `certificate`) says something about it, not what it is
    plain = Scenario.to_json
    monkeypatch.setattr(Scenario, "to_json",
                        lambda self: {**plain(self), "certificate": {"plan": ["push"]}})
    assert suite_hash(load_suite(a)) == digest


@pytest.mark.parametrize("ids", [["test-slight-000", "test-moderate-000"],
                                 ["train-slight-000", "train-dense-000", "test-dense-003"]])
def test_train_refuses_a_suite_holding_test_scenarios(ids, tmp_path):
    """Every scenario says which split it belongs to: a held-out scene in a training folder
    (the whole test suite, or one copied in) is refused before any run is written."""
    folder = _copy(ids, tmp_path / "suite")
    db = f"sqlite:///{tmp_path / 'v.db'}"
    for args in (["train", "--preset", "smoke", "--scenarios", str(folder)],
                 ["sweep", "--methods", "vgpa", "--seeds", "0", "--preset", "smoke",
                  "--scenarios", str(folder)]):
        r = CliRunner().invoke(app, [*args, "--db", db, "--runs-dir", str(tmp_path / "runs")])
        assert r.exit_code == 2, r.output
        lines = r.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and "held-out" in lines[0]
    assert Store(db).list_runs() == [] and not (tmp_path / "runs").exists()


def test_the_shipped_test_suite_itself_is_refused(tmp_path):
    r = CliRunner().invoke(app, ["train", "--preset", "smoke", "--scenarios", str(TEST),
                                 "--db", f"sqlite:///{tmp_path / 'v.db'}"])
    assert r.exit_code == 2 and "60 of 60 scenarios belong to the held-out 'test' split" in \
        r.output
    # nor does the detector learn from held-out scenes (its dataset is rendered from a suite)
    r = CliRunner().invoke(app, ["detector", "dataset", "--suite", str(TEST), "--out",
                                 str(tmp_path / "ds"), "--images", "2"])
    assert r.exit_code == 2 and "held-out" in r.output and not (tmp_path / "ds").exists()


# ---------------------------------------------------------------------------- one method record
def test_a_config_contradicting_its_method_is_a_one_line_error(tmp_path):
    db = f"sqlite:///{tmp_path / 'v.db'}"
    cases = [(["--method", "vgpa", "--config", '{"paes": false}'], "method 'no-paes'"),
             (["--method", "no-vg", "--config", '{"vision_guidance": true}'], "method 'vgpa'"),
             (["--method", "hac", "--config", '{"paes": true}'], "no registered method"),
             (["--method", "vgpa", "--config", '{"method": "flat"}'], "config says method"),
             (["--method", "vgpa-dagger", "--config",
               '{"start": {"finetune": {"arm": "ibrl"}}}'], "method 'vgpa-ibrl'"),
             (["--method", "vgpa-ibrl", "--config", '{"low": {"learns": true}}'],
              "no registered method")]
    for args, message in cases:
        r = CliRunner().invoke(app, ["train", "--preset", "smoke", "--scenarios", str(TRAIN),
                                     "--db", db, "--runs-dir", str(tmp_path / "runs"), *args])
        lines = r.output.strip().splitlines()
        assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), r.output
        assert message in lines[0], lines[0]
    assert Store(db).list_runs() == []


def test_a_stored_run_whose_config_contradicts_its_method_is_not_resumed(tmp_path):
    """Before issue 14 `--method vgpa` with `paes = false` stored a `vgpa` run that was
    NO-PAES; such a run is not continued under the wrong name."""
    from vgpa_cli.errors import VgpaError
    from vgpa_cli.training.runner import resume_run

    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    rid = store.create_run("vgpa-smoke-s0-old", "vgpa", "smoke",
                           {"method": "vgpa", "preset": "smoke", "paes": False}, 0,
                           str(tmp_path / "run"))
    with pytest.raises(VgpaError, match=f"run {rid}: method 'vgpa' stands for .* that is "
                                        "method 'no-paes'"):
        resume_run(rid, store)


def test_a_consistent_config_is_stored_under_its_method(tmp_path):
    from vgpa_cli.training.methods import run_settings

    from vgpa_cli.training.methods import method

    cfg, world = run_settings("no-paes", "smoke", '{"paes": false, "epochs": 3}', seed=4)
    assert (cfg.method, cfg.run.epochs, cfg.seed) == ("no-paes", 3, 4)
    assert (method("no-paes").paes, method("no-paes").vision_guidance) == (False, True)
    assert (method("hac").paes, method("hac").vision_guidance) == (False, False)


def test_no_method_file_names_code_and_one_may_extend_another():
    """A method's code is linked by imports (`methods.registry`), never named in its file;
    a file may `extends` another and then holds only what differs."""
    import tomllib

    from vgpa_cli.training import methods

    import re

    code_ref = re.compile(r"vgpa_cli\.[\w.]+:\w+")
    for name in methods.METHODS:
        head = tomllib.loads(methods.method_path(name).read_text()).get("method", {})
        assert not {"loop", "loader", "hook"} & set(head), name
        assert not [v for v in head.values() if isinstance(v, str) and code_ref.search(v)], name
    ibrl, dagger = methods.METHODS["vgpa-ibrl"], methods.METHODS["vgpa-dagger"]
    assert "extends" in methods.method_path("vgpa-ibrl").read_text()
    assert ibrl.train["low"] == dagger.train["low"] and ibrl.world == dagger.world
    assert ibrl.train["start"]["finetune"] == {"arm": "ibrl"}
    assert ibrl.stands_for == {**dagger.stands_for, "start.finetune.arm": "ibrl"}
    assert ibrl.summary != dagger.summary and ibrl.start == "imitation+finetune"


def test_one_record_per_method_covers_training_loaders_and_baselines(monkeypatch):
    from vgpa_cli.teachers import baselines
    from vgpa_cli.cli import eval as eval_cli
    from vgpa_cli.training import methods

    from vgpa_cli.methods.registry import CODE

    assert set(CODE) == set(methods.METHODS)  # every record has its code, and no more
    for m in methods.METHODS.values():
        if m.kind == methods.TRAINED:
            assert callable(m.train_function()) and callable(CODE[m.name].loader)
        else:
            assert callable(CODE[m.name].factory)
    assert eval_cli.BASELINE_NAMES == methods.BASELINE_NAMES == ("direct", "scripted-push",
                                                                 "oracle")
    assert methods.PRIVILEGED == {"oracle"} and methods.METHODS["oracle"].label == \
        "oracle (privileged)"
    # a baseline's factory is looked up when used: a controller added to BASELINES later
    # (the oracle) needs no change here
    class Fake:
        name = "oracle"

    monkeypatch.setitem(baselines.BASELINES, "oracle", Fake)
    assert isinstance(methods.method("oracle").controller(), Fake)
    assert methods.method("direct").controller().name == "direct"
    with pytest.raises(Exception, match="unknown baseline 'hac'"):
        methods.method("hac", methods.BASELINE)


# ---------------------------------------------------------------------------- code version
def test_code_version_says_when_the_tree_was_dirty(tmp_path):
    from vgpa_cli import __version__
    from vgpa_cli.db.records import code_version

    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(tmp_path)]
    subprocess.run([*git, "init", "-q"], check=True)
    (tmp_path / "a.py").write_text("x = 1\n")
    subprocess.run([*git, "add", "a.py"], check=True)
    subprocess.run([*git, "commit", "-qm", "one"], check=True)
    clean = code_version(tmp_path)
    assert clean.startswith(f"{__version__}+g") and not clean.endswith(".dirty")
    (tmp_path / "a.py").write_text("x = 2\n")
    code_version.cache_clear()
    assert code_version(tmp_path) == clean + ".dirty"
    code_version.cache_clear()


# ---------------------------------------------------------------------------- structure
PACKAGE = ROOT / "vgpa_cli"


def _imports(path: Path) -> set[str]:
    import ast

    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_sb3_private_members_and_checkpoint_mechanics_live_in_one_place_each():
    private = ("_last_obs", "_sample_action(", "_compute_episode_length", "_current_ep_start")
    mechanics = (".rename(", "rng.pkl", "random.setstate")
    found: dict[str, set[str]] = {w: set() for w in private + mechanics}
    for path in PACKAGE.rglob("*.py"):
        # a data frame's column rename is not a file swap
        text = path.read_text().replace(".rename(columns=", "")
        for word in found:
            if word in text:
                found[word].add(path.relative_to(PACKAGE).as_posix())
    # the adapter, and SB3's extension points overridden in subclasses: PAES's behaviour
    # policy (`_sample_action`) and the HER buffer's own vectorised sampler
    adapter, owners = "rl/sb3_adapter.py", {"rl/ddpg.py", "rl/her.py"}
    for word in private:
        assert found[word] <= {adapter} | owners, (word, found[word])
    assert found["rng.pkl"] == {"training/checkpoint.py"}
    assert found[".rename("] == {"training/checkpoint.py"}
    assert found["random.setstate"] == {"training/checkpoint.py"}
