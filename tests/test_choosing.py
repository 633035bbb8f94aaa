"""Issue 37: choosing refuses test.

`vgpa ship`, the benches and every evaluation whose purpose is a choice (a purpose that
starts with `choose`: `suites.is_choice`) refuse a held-out split — by content, whatever the
label — with one line `error: …` and exit code 2, before anything is evaluated or trained.
An evaluation that reports (no purpose, `report: …`) may read test.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.io import load_scenario, load_suite, write_scenario
from vgpa_cli.suites import is_choice, refuse_choice_on_held_out

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO / "scenarios"
RECORD = REPO / "results" / "vgpa-results.db"


def _one_error_line(r) -> str:
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert "\n" not in line and line.startswith("error:"), r.output
    assert "Traceback" not in r.output
    return line


def disguised_val(tmp_path: Path) -> Path:
    """A 'val' folder of two val scenes and one test scene relabelled val."""
    folder = tmp_path / "val"
    folder.mkdir()
    for s in load_suite(ROOT / "val")[:2]:
        write_scenario(s, folder)
    s = load_scenario(ROOT / "test" / "test-moderate-003.json")
    write_scenario(dataclasses.replace(s, id="val-moderate-999", suite="val", seed=7,
                                       certificate=None), folder)
    return folder


def test_what_a_choosing_purpose_is():
    assert is_choice("choose seed: vgpa-ibrl") and is_choice("choose push arm: x")
    assert is_choice("  Choose the detector")
    assert not is_choice(None) and not is_choice("") and not is_choice("report: vgpa 4x")
    assert not is_choice("ladder: ddpg on stand")
    test = load_suite(ROOT / "test")[:2]
    refuse_choice_on_held_out(test, None)  # a report may read test …
    refuse_choice_on_held_out(test, "report: Table I")
    with pytest.raises(VgpaError, match="an evaluation made to choose"):  # … a choice not
        refuse_choice_on_held_out(test, "choose seed: vgpa")


def test_ship_on_the_test_split_exits_2_with_one_line(tmp_path):
    db = tmp_path / "v.db"
    r = CliRunner().invoke(app, ["ship", "--method", "vgpa-ibrl", "--suite",
                                 str(ROOT / "test"), "--db", f"sqlite:///{db}", "--dry-run"])
    line = _one_error_line(r)
    assert "held-out" in line and "choosing the seed that ships" in line
    assert not db.exists()  # refused before the database is even opened


def test_ship_on_a_val_folder_holding_a_test_scene_is_refused(tmp_path):
    r = CliRunner().invoke(app, ["ship", "--method", "vgpa-ibrl", "--suite",
                                 str(disguised_val(tmp_path)), "--db",
                                 f"sqlite:///{tmp_path / 'v.db'}", "--dry-run"])
    line = _one_error_line(r)
    assert "val-moderate-999" in line and "test-moderate-003" in line


def test_a_choosing_eval_on_test_exits_2_and_records_nothing(tmp_path):
    db = tmp_path / "v.db"
    r = CliRunner().invoke(app, ["eval", "--baseline", "direct", "--suite",
                                 str(disguised_val(tmp_path)), "--trials", "1", "--db",
                                 f"sqlite:///{db}", "--purpose", "choose detector: color"])
    line = _one_error_line(r)
    assert "choose detector: color" in line and "test-moderate-003" in line
    assert not db.exists()


def test_a_choosing_compare_of_recorded_test_evaluations_exits_2(tmp_path):
    record = tmp_path / "record.db"
    shutil.copy(RECORD, record)
    runner = CliRunner()
    r = runner.invoke(app, ["compare", "eval:7", "eval:1", "--db", f"sqlite:///{record}",
                            "--purpose", "choose seed: vgpa-ibrl"])
    line = _one_error_line(r)
    assert "eval:7" in line and "held-out" in line
    r = runner.invoke(app, ["compare", "eval:7", "eval:1", "--db", f"sqlite:///{record}"])
    assert r.exit_code == 0, r.output  # the same comparison reported, not chosen: allowed
    r = runner.invoke(app, ["compare", "baseline:direct", "baseline:oracle", "--suite",
                            str(ROOT / "test"), "--db", f"sqlite:///{record}",
                            "--purpose", "choose the baseline"])
    assert "held-out" in _one_error_line(r)


def test_the_record_refuses_a_choosing_evaluation_on_a_held_out_split(tmp_path):
    from vgpa_cli.db.store import Store

    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    with pytest.raises(VgpaError, match="held-out"):
        store.create_evaluation("direct", "x", "state", 3, suite_split="test",
                                purpose="choose seed: direct")
    assert store.create_evaluation("direct", "x", "state", 3, suite_split="test",
                                   purpose="report: Table I") > 0
    assert store.create_evaluation("direct", "x", "state", 3, suite_split="val",
                                   purpose="choose seed: direct") > 0


def test_a_bench_evaluation_must_say_its_purpose_and_a_choice_refuses_test(tmp_path):
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.push_bench import store_push_evaluation

    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    test = load_suite(ROOT / "test")[:1]
    with pytest.raises(TypeError, match="purpose"):  # required: no default
        store_push_evaluation(store, [], test, 1, "push-bench:x", suite="t",
                              perception="state", world=None)
    with pytest.raises(VgpaError, match="held-out"):
        store_push_evaluation(store, [], test, 1, "push-bench:x", suite="t",
                              perception="state", world=None, purpose="choose push arm: x")


def _script(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "VGPA_WORKERS": "1"}
    return subprocess.run([sys.executable, *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def _one_line_exit_2(p: subprocess.CompletedProcess) -> str:
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), p.stderr
    return lines[0]


def test_the_push_bench_refuses_to_choose_on_test(tmp_path):
    p = _script(str(REPO / "benchmarks" / "push_bench.py"), "--arm", "none", "--seeds", "0",
                "--suite", str(ROOT / "test"), "--db", f"sqlite:///{tmp_path / 'b.db'}",
                cwd=tmp_path)
    line = _one_line_exit_2(p)
    assert "choosing a push arm" in line and "held-out" in line
    assert not (tmp_path / "b.db").exists() and not (tmp_path / "reports").exists()


def test_the_ladder_refuses_a_rung_whose_val_holds_a_test_scene(tmp_path):
    ladder = tmp_path / "ladder"
    for split in ("train", "val"):
        shutil.copytree(ROOT / "ladder" / "stand" / split, ladder / "stand" / split)
    doc = json.loads((ROOT / "ladder" / "stand" / "test" / "test-stand-003.json").read_text())
    doc.update(id="val-stand-999", suite="val")
    (ladder / "stand" / "val" / "val-stand-999.json").write_text(json.dumps(doc))
    p = _script(str(REPO / "benchmarks" / "ladder.py"), "--learners", "none", "--rungs",
                "stand", "--ladder", str(ladder), "--db", f"sqlite:///{tmp_path / 'l.db'}",
                cwd=tmp_path)
    line = _one_line_exit_2(p)
    assert "val-stand-999" in line and "test-stand-003" in line
    assert not (tmp_path / "l.db").exists()
