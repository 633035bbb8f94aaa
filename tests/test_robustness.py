"""Issue 15, the rest: `vgpa eval/render --shift`, what a shifted evaluation records, Table I
rows apart, the robustness report worked by hand, `benchmarks/robustness.py`, schema 3."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from tests.conftest import THREE, hand_eval

from vgpa_cli.teachers.baselines import make_baseline
from vgpa_cli.cli.app import app
from vgpa_cli.db import SCHEMA_VERSION, Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.perception import make_env
from vgpa_cli.evaluation.protocol import evaluate, evaluate_missing, run_trial, trial_seed
from vgpa_cli.evaluation.shifts import resolve_shift, shift_digest
from vgpa_cli.reports.robustness import robustness_table, to_markdown
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.sim.shift import load_shift
from vgpa_cli.suites import suite_hash, suite_split

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "scenarios" / "test"
runner = CliRunner()



def _eval(url, suite, *extra, baseline="direct"):
    r = runner.invoke(app, ["eval", "--baseline", baseline, "--suite", str(suite), "--trials",
                            "1", "--perception", "state", "--db", url, *extra])
    assert r.exit_code == 0, r.output
    return r


# ---------------------------------------------------------------------------- vgpa eval --shift
def test_eval_shift_records_what_ran(suite3, tmp_path):
    url = f"sqlite:///{tmp_path / 'e.db'}"
    out = _eval(url, suite3, "--shift", "stem").output
    assert "shift stem" in out
    own = tmp_path / "big-fruit.toml"
    own.write_text('include = ["stem"]\n[fruit]\nradius_scale = [1.1, 1.2]\n')
    _eval(url, suite3, "--shift", str(own))
    _eval(url, suite3)
    store = Store(url)
    built_in, mine, plain = store.list_evaluations()
    # a built-in: its name and its ranges after includes
    stem = load_shift("stem")
    assert built_in.shift == "stem"
    assert built_in.shift_params["ranges"] == {
        k: {"lo": r.lo, "hi": r.hi, "log": r.log} for k, r in stem.ranges.items()}
    assert "(built in)" in built_in.shift_params["source"]
    # a file of the user's: its stem @ the digest of its ranges; the include resolved
    spec = resolve_shift(own)
    assert mine.shift == f"big-fruit@{spec.digest}" and len(spec.digest) == 8
    assert set(mine.shift_params["ranges"]) == {"fruit.radius_scale", *stem.ranges}
    assert mine.shift_params["source"] == str(own)
    assert (plain.shift, plain.shift_params) == ("", None)
    # each trial stores its draw: the sample its trial seed draws
    scen = {s.id: s for s in load_suite(suite3)}
    df = store.trials_frame()
    for row in df[df.evaluation_id == built_in.id].itertuples():
        assert json.loads(row.shift_sample) == stem.sample(
            trial_seed(scen[row.scenario_id], row.trial)).to_dict()
    assert df[df.evaluation_id == plain.id]["shift_sample"].isna().all()


def test_a_digest_is_of_the_ranges_only(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "sub" / "a.toml"
    b.parent.mkdir()
    a.write_text('description = "one"\n[stem]\nlength_scale = [0.9, 1.1]\n')
    b.write_text('# other formatting, description, folder\ndescription = "two"\n[stem]\n'
                 'length_scale = [ 0.9 , 1.1 ]\n')
    assert resolve_shift(a).name == resolve_shift(b).name
    b.write_text('[stem]\nlength_scale = [0.9, 1.2]\n')
    assert resolve_shift(a).name != resolve_shift(b).name
    assert resolve_shift(None).name == resolve_shift("none").name == ""
    assert shift_digest(None) == shift_digest({"no": "ranges"}) == ""


def _trajectory(shift, scen, trial=0) -> str:
    """A digest of every fruit's and the cup's position at every step of a direct trial."""
    env = make_env([scen], "state", shift=shift)
    h = hashlib.sha256()
    try:
        base = env.unwrapped

        def grab(_k):
            s = base.world_state
            for p in (s.ee, s.target.position, *(o.position for o in s.obstacles)):
                h.update(np.asarray(p, dtype=float).tobytes())
        run_trial(env, make_baseline("direct"), scen, trial, on_step=grab)
    finally:
        env.close()
    return h.hexdigest()


def test_a_physical_shift_changes_the_trial_and_is_the_same_trial_twice():
    scen = load_suite(SUITE)[0]
    plain = _trajectory(None, scen)
    assert _trajectory(None, scen) == plain
    for shift in ("fruit-size", "stem"):
        shifted = _trajectory(shift, scen)
        assert shifted != plain
        assert _trajectory(shift, scen) == shifted  # the same (scene, trial, shift): one world
    assert _trajectory("fruit-size", scen, trial=1) != _trajectory("fruit-size", scen)


def test_shifted_and_unshifted_trials_are_separate_table1_rows(suite3, tmp_path):
    url = f"sqlite:///{tmp_path / 'e.db'}"
    _eval(url, suite3)
    _eval(url, suite3, "--shift", "fruit-size")
    _eval(url, suite3, "--shift", "fruit-size")  # a re-run replaces, it does not double
    r = runner.invoke(app, ["report", "--db", url, "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    t = pd.read_csv(tmp_path / "rep" / "table1.csv")
    t["shift"] = t["shift"].fillna("")
    rows = t[t.level == "all"]
    assert sorted(rows["shift"]) == ["", "fruit-size"]
    assert rows["trials"].tolist() == [3, 3]
    # a shift of one name but other ranges (a built-in changed later) is a row of its own
    store = Store(url)
    scen = load_suite(suite3)
    eid = store.create_evaluation("direct", str(suite3), "state", 1, suite_hash=suite_hash(scen),
                                  suite_split=suite_split(scen), shift="fruit-size",
                                  shift_params={"ranges": {"fruit.radius_scale": {
                                      "lo": 0.5, "hi": 0.6, "log": False}}})
    for s in scen:
        store.add_trial(eid, scenario_id=s.id, level=s.level, trial=0, success=0,
                        failure_reason="timeout", harvest_time_s=9, sim_time_s=8,
                        compute_time_s=1, steps=200)
    store.finish_evaluation(eid)
    runner.invoke(app, ["report", "--db", url, "--out", str(tmp_path / "rep2")])
    t = pd.read_csv(tmp_path / "rep2" / "table1.csv")
    shifted = sorted(t[(t.level == "all")]["shift"].dropna())
    assert len(shifted) == 2 and all(s.startswith("fruit-size@") for s in shifted)


BAD = {
    "unknown key": ("[stem]\nlenght_scale = [0.9, 1.1]\n", "'stem.lenght_scale'"),
    "out of range": ("[fruit]\nradius_scale = [0.9, 3.0]\n", "'fruit.radius_scale'"),
}


@pytest.mark.parametrize("case", list(BAD))
@pytest.mark.parametrize("command", ["eval", "render"])
def test_a_bad_shift_is_one_line_and_exit_2_before_any_work(tmp_path, suite3, case, command):
    text, names = BAD[case]
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    db = tmp_path / "never.db"
    where = (["--suite", str(suite3)] if command == "eval" else
             ["--scenario", str(suite3 / f"{THREE[0]}.json")])
    r = runner.invoke(app, [command, "--baseline", "direct", *where, "--shift", str(bad),
                            "--db", f"sqlite:///{db}"])
    assert r.exit_code == 2, r.output
    assert r.output.startswith("error: ") and r.output.count("\n") == 1, r.output
    assert str(bad) in r.output and names in r.output and "Traceback" not in r.output
    assert not db.exists()  # nothing opened, nothing run
    r = runner.invoke(app, [command, "--baseline", "direct", *where, "--shift", "stems"])
    assert r.exit_code == 2 and r.output.startswith("error: unknown shift 'stems'")


def test_help_has_a_shift_example():
    for command, example in (("eval", "--shift lighting"), ("render", "--shift all")):
        r = runner.invoke(app, [command, "--help"])
        text = " ".join(r.output.split())
        assert r.exit_code == 0 and "Example" in text and example in text
    import vgpa_cli.cli.eval as ev
    import vgpa_cli.cli.render as rd
    assert "--shift camera-pose" in ev.__doc__ and "--shift camera-pose" in rd.__doc__


def test_render_shift_shows_the_shifted_trial(tmp_path):
    out = tmp_path / "s.gif"
    r = runner.invoke(app, ["render", "--baseline", "direct", "--scenario",
                            str(SUITE / f"{THREE[0]}.json"), "--shift", "fruit-size",
                            "--every", "50", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.is_file()


# ---------------------------------------------------------------------------- resuming
def test_evaluate_missing_under_a_shift_does_only_what_is_not_there(suite3, tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'm.db'}")
    scen = load_suite(suite3)
    kw = dict(baselines=["direct"], progress=False)
    assert len(evaluate_missing(store, scen, str(suite3), 1, "state", shift="stem", **kw)) == 1
    assert evaluate_missing(store, scen, str(suite3), 1, "state", shift="stem", **kw) == []
    # unshifted and another shift are other evaluations
    assert len(evaluate_missing(store, scen, str(suite3), 1, "state", **kw)) == 1
    assert len(evaluate_missing(store, scen, str(suite3), 1, "state", shift="fruit-mass",
                                **kw)) == 1
    assert sorted(e.shift for e in store.list_evaluations()) == ["", "fruit-mass", "stem"]


def test_an_env_of_another_shift_is_refused(suite3, tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'x.db'}")
    scen = load_suite(suite3)
    env = make_env(scen, "state", shift="stem")
    try:
        with pytest.raises(VgpaError, match="draws from shift 'stem'"):
            evaluate(make_baseline("direct"), scen, 1, "state", store, "direct", env=env,
                     progress=False)
        with pytest.raises(VgpaError, match="shift 'stem' but the evaluation is of 'lighting'"):
            evaluate(make_baseline("direct"), scen, 1, "state", store, "direct", env=env,
                     progress=False, shift="lighting")
    finally:
        env.close()


# ---------------------------------------------------------------------------- the report
def test_robustness_report_drops_worked_by_hand(tmp_path):
    url = f"sqlite:///{tmp_path / 'r.db'}"
    store = Store(url)
    scen = load_suite(SUITE)[:4]
    # direct: 3/4 unshifted, 1/4 under camera-pose → a drop of 50 points
    hand_eval(store, "direct", scen, None, (1, 1, 1, 0))
    hand_eval(store, "direct", scen, "camera-pose", (1, 0, 0, 0))
    hand_eval(store, "direct", scen, "camera-pose", (0, 0, 0, 0), perception="state")  # apart
    # scripted-push: only shifted — its drop is "–"
    hand_eval(store, "scripted-push", scen, "lighting", (1, 1, 0, 0))
    # the oracle: 4/4 both — privileged, a drop of 0
    hand_eval(store, "oracle", scen, None, (1, 1, 1, 1))
    hand_eval(store, "oracle", scen, "camera-pose", (1, 1, 1, 1))
    # vgpa, two seeds: unshifted 4/4 and 2/4, under camera-pose 2/4 and 2/4
    for seed, (plain, shifted) in enumerate([((1, 1, 1, 1), (1, 1, 0, 0)),
                                             ((1, 1, 0, 0), (0, 0, 1, 1))]):
        rid = store.create_run(f"vgpa-s{seed}", "vgpa", "default", {}, seed, "runs/x")
        store.set_status(rid, "FINISHED")
        hand_eval(store, "vgpa", scen, None, plain, run_id=rid)
        hand_eval(store, "vgpa", scen, "camera-pose", shifted, run_id=rid)
    t = robustness_table(store.trials_frame())
    by = {(r.method, r.shift): r for r in t.itertuples()}
    assert set(t.perception) == {"camera"} and set(t.suite) == {suite_hash(scen)[:12]}
    d = by[("direct", "camera-pose")]
    assert (d.success_rate, d.unshifted_rate, d.drop_points) == (0.25, 0.75, pytest.approx(50))
    assert pd.isna(d.seed_ci_low) and pd.isna(d.drop_seed_ci_low)
    assert pd.isna(by[("scripted-push", "lighting")].drop_points)
    o = by[("oracle", "camera-pose")]
    assert bool(o.privileged) and o.drop_points == 0
    v = by[("vgpa", "camera-pose")]
    assert (v.runs, v.success_rate, v.unshifted_rate) == (2, 0.5, 0.75)
    assert v.drop_points == pytest.approx(25)
    # seeds: both runs at 0.5 under the shift (no spread); their own drops 50 and 0 points —
    # resampling two values gives means 0, 25, 50 with chances ¼, ½, ¼: the interval [0, 50]
    assert (v.seed_ci_low, v.seed_ci_high) == (0.5, 0.5)
    assert (v.drop_runs, v.drop_seed_ci_low, v.drop_seed_ci_high) == (2, 0.0, 50.0)
    # order: none first, then the built-ins' order; the oracle last
    assert [(r.method, r.shift) for r in t.itertuples()][:2] == [("direct", "none"),
                                                                 ("direct", "camera-pose")]
    assert t["method"].tolist()[-1] == "oracle"
    md = to_markdown(t)
    assert "| direct | 75.0 | 25.0 (+50.0) |" in md
    assert "| scripted-push | lighting | – | 4 | 50.0 |" in md and "oracle (privileged)" in md
    assert "[+0.0, +50.0]" in md
    # vgpa report writes it beside Table I
    out = tmp_path / "rep"
    r = runner.invoke(app, ["report", "--db", url, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert {"robustness.md", "robustness.csv", "robustness.png"} <= {p.name for p in
                                                                      out.iterdir()}
    csv = pd.read_csv(out / "robustness.csv")
    assert csv.loc[(csv.method == "direct") & (csv["shift"] == "camera-pose"),
                   "drop_points"].item() == pytest.approx(50)


def test_a_shift_on_some_seeds_is_compared_with_those_seeds_unshifted(tmp_path):
    """Seeds 0 and 1 unshifted (4/4 and 0/4: the pooled row 50 %), only seed 0 under
    `all` (2/4): the drop is seed 0's own 100 − 50 = 50 points, not the pool's 50 − 50 = 0."""
    store = Store(f"sqlite:///{tmp_path / 'r.db'}")
    scen = load_suite(SUITE)[:4]
    for seed, plain in enumerate([(1, 1, 1, 1), (0, 0, 0, 0)]):
        rid = store.create_run(f"vgpa-s{seed}", "vgpa", "default", {}, seed, "runs/x")
        store.set_status(rid, "FINISHED")
        hand_eval(store, "vgpa", scen, None, plain, run_id=rid)
        if seed == 0:
            hand_eval(store, "vgpa", scen, "all", (1, 1, 0, 0), run_id=rid)
    by = {r.shift: r for r in robustness_table(store.trials_frame()).itertuples()}
    assert (by["none"].runs, by["none"].success_rate) == (2, 0.5)  # Table I's own row
    assert (by["all"].runs, by["all"].unshifted_rate) == (1, 1.0)
    assert by["all"].drop_points == pytest.approx(50)


def test_report_without_shifted_evaluations_writes_no_robustness_table(tmp_path):
    url = f"sqlite:///{tmp_path / 'r.db'}"
    hand_eval(Store(url), "direct", load_suite(SUITE)[:2], None, (1, 0))
    out = tmp_path / "rep"
    r = runner.invoke(app, ["report", "--db", url, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "table1.md").is_file() and not (out / "robustness.md").exists()


# ---------------------------------------------------------------------------- the benchmark
def _benchmark():
    spec = importlib.util.spec_from_file_location("robustness_bench",
                                                  ROOT / "benchmarks" / "robustness.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_evaluates_what_is_missing_and_writes_the_table(suite3, tmp_path, capsys):
    bench = _benchmark()
    url = f"sqlite:///{tmp_path / 'b.db'}"
    args = ["--db", url, "--suite", str(suite3), "--trials", "1", "--perception", "state",
            "--methods", "direct", "--shifts", "stem", "--out", str(tmp_path / "rep")]
    assert bench.main(args) == 0
    assert [(e.method, e.shift) for e in Store(url).list_evaluations()] == [("direct", ""),
                                                                           ("direct", "stem")]
    report = json.loads((tmp_path / "rep" / "robustness.json").read_text())
    assert report["suite_hash"] == suite_hash(load_suite(suite3))
    assert [(r["method"], r["shift"]) for r in report["table"]] == [("direct", "none"),
                                                                   ("direct", "stem")]
    assert (tmp_path / "rep" / "robustness.md").is_file()
    capsys.readouterr()
    assert bench.main(args) == 0  # run again: nothing left to do
    assert len(Store(url).list_evaluations()) == 2
    assert capsys.readouterr().out.count("already evaluated") == 2
    assert bench.main([*args[:-4], "--shifts", "nonsense", "--out", "x"]) == 2
    assert "error: unknown shift 'nonsense'" in capsys.readouterr().err


# ---------------------------------------------------------------------------- schema 3
def test_a_schema_2_database_is_migrated_to_take_shift_samples(tmp_path):
    path = tmp_path / "v2.db"
    url = f"sqlite:///{path}"
    eid = Store(url).create_evaluation("direct", "s", "state", 1)
    con = sqlite3.connect(path)
    con.execute("ALTER TABLE trials DROP COLUMN shift_sample")
    con.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    store = Store(url)  # every open checks the version
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM meta").fetchone() == (str(SCHEMA_VERSION),)
    assert "shift_sample" in {r[1] for r in con.execute("PRAGMA table_info(trials)")}
    con.close()
    store.add_trial(eid, scenario_id="a", level="slight", trial=0, success=1, harvest_time_s=1,
                    sim_time_s=1, compute_time_s=0, steps=1, shift_sample={"seed": 5})
    assert json.loads(store.trials_frame()["shift_sample"].item()) == {"seed": 5}


def test_a_sensor_shift_under_state_perception_says_it_reaches_no_policy(suite3, tmp_path):
    url = f"sqlite:///{tmp_path / 'n.db'}"
    assert "no policy sees it" in _eval(url, suite3, "--shift", "lighting").output
    assert "no policy sees it" not in _eval(url, suite3, "--shift", "all").output
