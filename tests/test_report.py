"""Table I from a fixture database, worked by hand; `vgpa report` and `vgpa runs`."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.db import Store
from vgpa_cli.reports.table1 import wilson_interval


def _trial(store, eid, sid, level, k, ok, t):
    store.add_trial(eid, scenario_id=sid, level=level, trial=k, success=ok,
                    failure_reason=None if ok else "swallowed_obstacle", harvest_time_s=t,
                    sim_time_s=t - 0.5, compute_time_s=0.5, steps=40)


@pytest.fixture()
def fixture_db(tmp_path):
    url = f"sqlite:///{tmp_path / 'r.db'}"
    s = Store(url)
    stale = s.create_evaluation("direct", "scenarios/test", "state", 2)   # replaced below
    _trial(s, stale, "a", "slight", 0, 0, 9.0)
    s.finish_evaluation(stale)
    e = s.create_evaluation("direct", "scenarios/test", "state", 2)
    # slight: 2 of 4 succeed, in 2.0 s and 3.0 s; dense: 0 of 2
    for k, (ok, t) in enumerate([(1, 2.0), (0, 8.0)]):
        _trial(s, e, "a", "slight", k, ok, t)
    for k, (ok, t) in enumerate([(1, 3.0), (0, 8.0)]):
        _trial(s, e, "b", "slight", k, ok, t)
    for k in range(2):
        _trial(s, e, "c", "dense", k, 0, 8.0)
    s.finish_evaluation(e)
    killed = s.create_evaluation("scripted-push", "scenarios/test", "state", 2)  # unfinished
    _trial(s, killed, "a", "slight", 0, 1, 4.0)
    rid = s.create_run("vgpa-smoke-s0-1", "vgpa", "smoke", {"epochs": 2}, 0, "runs/x")
    s.add_epoch(rid, epoch=1, high_success=0.25, low_success=0.5)
    s.add_epoch(rid, epoch=2, high_success=0.5, low_success=0.75)
    return url


def test_wilson_interval_by_hand():
    # k=2, n=4: p=0.5, z²/n=0.96036; centre 0.5, half = z/1.96036·√(0.0625+0.060023) = 0.34996
    lo, hi = wilson_interval(2, 4)
    assert lo == pytest.approx(0.15004, abs=1e-4) and hi == pytest.approx(0.84996, abs=1e-4)
    # k=0, n=2: centre = (z²/4)/(1+z²/2) = 0.96036/2.92073 = 0.32881 = half
    lo, hi = wilson_interval(0, 2)
    assert lo == 0.0 and hi == pytest.approx(0.65762, abs=1e-4)


def test_report_gives_the_table_worked_by_hand(fixture_db, tmp_path):
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "--db", fixture_db, "--out", str(out)])
    assert r.exit_code == 0, r.output
    t = pd.read_csv(out / "table1.csv")
    # only the latest finished evaluation counts: the stale one and the killed one do not
    assert t["method"].unique().tolist() == ["direct"]
    rows = {r.level: r for r in t.itertuples()}
    assert list(rows) == ["slight", "dense", "all"]
    assert (rows["slight"].trials, rows["slight"].successes) == (4, 2)
    assert rows["slight"].success_rate == pytest.approx(0.5)
    assert rows["slight"].ci_low == pytest.approx(0.15004, abs=1e-4)
    assert rows["slight"].mean_harvest_time_s == pytest.approx(2.5)  # (2.0 + 3.0) / 2
    assert rows["dense"].success_rate == 0.0 and pd.isna(rows["dense"].mean_harvest_time_s)
    assert (rows["all"].trials, rows["all"].successes) == (6, 2)
    md = (out / "table1.md").read_text()
    assert "| direct | state | – | slight | – | 4 | 50.0 | [15.0, 85.0] | – | 2.50 |" in md
    assert rows["slight"].runs == 0 and pd.isna(rows["slight"].seed_ci_low)
    tex = (out / "table1.tex").read_text()
    assert r"\begin{tabular}" in tex and "50.0" in tex
    assert (out / "curves" / "run-1-vgpa-smoke-s0-1.png").stat().st_size > 1000


def test_table1_seed_interval_by_hand():
    """Two runs of one method on the same 4 slight trials: 1/4 and 3/4 succeed. Pooled 4/8;
    the runs' rates are 0.25 and 0.75, and with two values the percentile bootstrap interval
    is [min, max] (each extreme is drawn twice with chance 1/4 > 2.5 %)."""
    from vgpa_cli.reports.table1 import level_summary

    rows = [{"method": "vgpa", "perception": "state", "level": "slight", "run_id": rid,
             "success": ok, "harvest_time_s": 1.0}
            for rid, oks in ((1, [1, 0, 0, 0]), (2, [1, 1, 1, 0])) for ok in oks]
    t = level_summary(pd.DataFrame(rows)).set_index("level")
    r = t.loc["slight"]
    assert (r.trials, r.successes, r.runs) == (8, 4, 2)
    assert r.success_rate == 0.5
    assert (r.seed_ci_low, r.seed_ci_high) == (0.25, 0.75)
    # one run: no interval over seeds
    one = level_summary(pd.DataFrame([x for x in rows if x["run_id"] == 1])).set_index("level")
    assert one.loc["slight"].runs == 1 and pd.isna(one.loc["slight"].seed_ci_low)


def test_runs_list_and_show(fixture_db, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    r = CliRunner().invoke(app, ["runs", "list", "--db", fixture_db])
    assert r.exit_code == 0 and "vgpa-smoke-s0-1" in r.output
    r = CliRunner().invoke(app, ["runs", "show", "1", "--db", fixture_db])
    assert r.exit_code == 0 and "RUNNING" in r.output and "0.750" in r.output
    r = CliRunner().invoke(app, ["runs", "show", "7", "--db", fixture_db])
    assert r.exit_code == 2 and "unknown run id 7" in r.output


# ---------------------------------------------------------------------------- issue 14: keys
def _eval(store, method, suite_dir, perception="state", detector=None, shift="", oks=(1, 0),
          run_id=None, search=None):
    """A finished evaluation of `method` on the scenarios in `suite_dir`, recorded as
    `evaluate` records it (the suite's content hash and split)."""
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import suite_hash, suite_split

    scen = load_suite(suite_dir)
    eid = store.create_evaluation(method, str(suite_dir), perception, 1, run_id=run_id,
                                  detector=detector, suite_hash=suite_hash(scen),
                                  suite_split=suite_split(scen), shift=shift)
    for s, ok in zip(scen, oks):
        store.add_trial(eid, scenario_id=s.id, level="slight", trial=0, success=ok,
                        failure_reason=None if ok else "timeout", harvest_time_s=3.0,
                        sim_time_s=2.5, compute_time_s=0.5, steps=60, search_time_s=search)
    store.finish_evaluation(eid)
    return eid


@pytest.fixture()
def two_suites(tmp_path):
    """Two scenes of the held-out suite and two of the training suite, as folders."""
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "scenarios"
    out = {}
    for split, ids in (("test", ["test-slight-000", "test-slight-001"]),
                       ("train", ["train-slight-000", "train-slight-001"])):
        d = tmp_path / split
        d.mkdir()
        for sid in ids:
            shutil.copy(root / split / f"{sid}.json", d / f"{sid}.json")
        out[split] = d
    return out


def _report(url, out, *extra):
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(out), *extra])
    assert r.exit_code == 0, r.output
    t = pd.read_csv(out / "table1.csv")
    text = ["suite", "split", "detector", "weights", "shift", "world"]
    t[text] = t[text].fillna("").astype(str)
    return t, (out / "table1.md").read_text()


def test_a_later_eval_on_another_suite_does_not_replace_the_held_out_row(two_suites, tmp_path):
    url = f"sqlite:///{tmp_path / 'k.db'}"
    s = Store(url)
    _eval(s, "direct", two_suites["test"], oks=(1, 1))
    _eval(s, "direct", two_suites["train"], oks=(0, 0))  # later, on the training suite
    t, md = _report(url, tmp_path / "rep")
    assert {"suite", "detector", "split", "shift", "privileged"} <= set(t.columns)
    rows = t[t.level == "all"].set_index("split")
    assert rows.loc["test", "success_rate"] == 1.0 and rows.loc["train", "success_rate"] == 0.0
    # one heading per suite, the held-out one first, then the other
    assert md.index("held-out (test split)") < md.index("train split")
    assert t["split"].tolist()[0] == "test"


def test_rows_of_other_detectors_shifts_and_regenerated_suites_are_never_pooled(
        two_suites, tmp_path):
    import json

    url = f"sqlite:///{tmp_path / 'k.db'}"
    s = Store(url)
    _eval(s, "direct", two_suites["test"], "camera", "color", oks=(1, 1))
    _eval(s, "direct", two_suites["test"], "camera", "mask", oks=(0, 1))
    _eval(s, "direct", two_suites["test"], "state", oks=(1, 0))
    _eval(s, "direct", two_suites["test"], "state", shift="camera_pose", oks=(0, 0))
    t, md = _report(url, tmp_path / "rep")
    rows = t[t.level == "all"]
    got = sorted(zip(rows.perception, rows.detector, rows["shift"], rows.success_rate))
    assert got == [("camera", "color", "", 1.0), ("camera", "mask", "", 0.5),
                   ("state", "", "", 0.5), ("state", "", "camera_pose", 0.0)]
    assert "| shift |" in md  # the suite has a shifted row: the column is shown
    # the same folder regenerated (other content) is another suite, not a replacement
    f = two_suites["test"] / "test-slight-000.json"
    doc = json.loads(f.read_text())
    doc["target"]["mass"] += 0.001
    f.write_text(json.dumps(doc))
    _eval(s, "direct", two_suites["test"], "state", oks=(1, 1))
    t, _ = _report(url, tmp_path / "rep2")
    state = t[(t.level == "all") & (t.perception == "state") & (t["shift"] == "")]
    assert sorted(state.success_rate) == [0.5, 1.0] and state.suite.nunique() == 2


def test_report_suite_selects_one_suite(two_suites, tmp_path):
    url = f"sqlite:///{tmp_path / 'k.db'}"
    s = Store(url)
    _eval(s, "direct", two_suites["test"])
    _eval(s, "scripted-push", two_suites["train"])
    t, md = _report(url, tmp_path / "rep", "--suite", str(two_suites["train"]))
    assert t["method"].unique().tolist() == ["scripted-push"] and set(t.split) == {"train"}
    assert "held-out (test split)" not in md and "train split" in md
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(tmp_path / "r3"),
                                 "--suite", str(tmp_path / "nowhere")])
    assert r.exit_code == 2 and r.output.startswith("error:")


def test_privileged_rows_are_labelled(two_suites, tmp_path):
    url = f"sqlite:///{tmp_path / 'k.db'}"
    s = Store(url)
    _eval(s, "oracle", two_suites["test"], oks=(1, 1), search=1.5)
    _eval(s, "direct", two_suites["test"])
    t, md = _report(url, tmp_path / "rep")
    by = t[t.level == "all"].set_index("method")
    assert bool(by.loc["oracle", "privileged"]) and not bool(by.loc["direct", "privileged"])
    assert by.loc["oracle", "mean_search_time_s"] == pytest.approx(1.5)
    assert by.loc["oracle", "mean_harvest_time_s"] == pytest.approx(3.0)  # search not in it
    assert "| oracle (privileged) | state |" in md


def test_a_run_at_another_budget_than_its_preset_s_is_its_own_row(tmp_path):
    """Issue 32's 4x `vgpa` run is not a third seed of `vgpa` at the default budget: two
    runs of one method, one asking for 4 times its preset's episodes, are two rows."""
    from vgpa_cli.reports.table1 import budget_label, table1

    s = Store(f"sqlite:///{tmp_path / 'b.db'}")
    for name, epochs in (("vgpa-default-s0-a", 100), ("vgpa-default-s0-b", 400)):
        rid = s.create_run(name, "vgpa", "default",
                           {"preset": "default", "run": {"epochs": epochs,
                                                         "episodes_per_epoch": 50}}, 0, "runs/x")
        e = s.create_evaluation("vgpa", "scenarios/test", "state", 1, run_id=rid)
        _trial(s, e, "a", "slight", 0, int(epochs == 400), 3.0)
        s.finish_evaluation(e)
    rows = table1(s.trials_frame())
    rows = rows[rows["level"] == "all"].set_index("method")
    assert sorted(rows.index) == ["vgpa", "vgpa[4x budget]"]
    assert (rows.loc["vgpa", "success_rate"], rows.loc["vgpa[4x budget]", "success_rate"]) \
        == (0.0, 1.0)
    # the old flat config reads the same; an unknown preset or budget names nothing
    assert budget_label("default", 20000) == "4x budget" and budget_label("default", 5000) == ""
    assert budget_label(None, 20000) == "" and budget_label("default", None) == ""
    assert budget_label("default", 30000) == "paper budget"  # configs/vgpa-paper.toml
    assert budget_label("paper", 30000) == "" and budget_label("default", 15000) == "3x budget"


def test_a_seed_trained_again_replaces_its_earlier_run_in_table1(tmp_path):
    """Issue 37's five seeds re-train seeds 0-2 of issue 25's vgpa-ibrl: a later run of the
    same method and seed replaces the earlier one in Table I (not a sixth to eighth seed);
    runs of other seeds still pool, and a budget's own row is untouched."""
    from vgpa_cli.reports.table1 import table1

    s = Store(f"sqlite:///{tmp_path / 's.db'}")

    def run(name, seed, ok, epochs=100):
        rid = s.create_run(name, "vgpa-ibrl", "default",
                           {"preset": "default", "run": {"epochs": epochs,
                                                         "episodes_per_epoch": 50}}, seed, "x")
        e = s.create_evaluation("vgpa-ibrl", "scenarios/test", "state", 1, run_id=rid)
        _trial(s, e, "a", "slight", 0, ok, 3.0)
        s.finish_evaluation(e)

    run("old-s0", 0, 0)
    run("old-s1", 1, 0)
    run("new-s0", 0, 1)  # seed 0 again: replaces old-s0
    run("new-s2", 2, 1)
    run("long-s0", 0, 0, epochs=400)  # its own row
    rows = table1(s.trials_frame())
    rows = rows[rows["level"] == "all"].set_index("method")
    assert rows.loc["vgpa-ibrl", "trials"] == 3  # new-s0, old-s1, new-s2
    assert rows.loc["vgpa-ibrl", "success_rate"] == pytest.approx(2 / 3)
    assert rows.loc["vgpa-ibrl[4x budget]", "trials"] == 1
