"""The evaluation protocol and `vgpa eval`: rows written, seeds shared, errors, a killed eval."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import THREE

from vgpa_cli.cli.app import app
from vgpa_cli.config import WorldConfig
from vgpa_cli.db import Store
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.scenarios.io import load_suite

SUITE = Path("scenarios/test")



def test_eval_writes_exactly_the_expected_rows(suite3, tmp_path):
    url = f"sqlite:///{tmp_path / 'e.db'}"
    r = CliRunner().invoke(app, ["eval", "--baseline", "direct", "--suite", str(suite3),
                                 "--trials", "2", "--perception", "state", "--db", url])
    assert r.exit_code == 0, r.output
    store = Store(url)
    (ev,) = store.list_evaluations()
    assert (ev.method, ev.run_id, ev.perception, ev.trials_per_scene, ev.finished,
            ev.n_trials) == ("direct", None, "state", 2, True, 6)
    df = store.trials_frame()
    assert sorted(zip(df["scenario_id"], df["trial"])) == sorted(
        (s, k) for s in THREE for k in (0, 1))
    assert sorted(set(zip(df["scenario_id"], df["level"]))) == sorted(
        (s, s.split("-")[1]) for s in THREE)
    assert ((df["harvest_time_s"] - df["sim_time_s"] - df["compute_time_s"]).abs() < 1e-9).all()
    assert (df["compute_time_s"] > 0).all() and (df["steps"] >= 1).all()
    # a failed trial names its reason; a success has none
    assert (df["failure_reason"].isna() == (df["success"] == 1)).all()
    assert "slight" in r.output and "all" in r.output


def test_trial_seed_depends_on_scene_and_trial_only():
    a, b = load_suite(SUITE)[:2]
    assert trial_seed(a, 0) == trial_seed(a, 0)
    assert len({trial_seed(a, 0), trial_seed(a, 1), trial_seed(b, 0)}) == 3


@pytest.mark.parametrize("args, message", [
    (["--baseline", "direct", "--suite", "/nonexistent/suite"], "no such scenario suite"),
    (["--run", "41", "--suite", str(SUITE)], "unknown run id 41"),
    (["--baseline", "direct", "--suite", str(SUITE), "--db", "::bad::"], "bad database URL"),
    (["--baseline", "teleport", "--suite", str(SUITE)], "unknown baseline"),
])
def test_bad_input_is_one_line_exit_2(args, message, tmp_path):
    db = [] if "--db" in args else ["--db", f"sqlite:///{tmp_path / 'x.db'}"]
    r = CliRunner().invoke(app, ["eval", *args, *db])
    assert r.exit_code == 2
    assert message in r.output
    assert "Traceback" not in r.output and r.output.count("error:") == 1


def test_killed_eval_keeps_the_trials_written(tmp_path):
    url = f"sqlite:///{tmp_path / 'k.db'}"
    env = {**os.environ, "VGPA_DB": url}
    proc = subprocess.Popen([sys.executable, "-m", "vgpa_cli.cli.app", "eval", "--baseline",
                             "scripted-push", "--suite", str(SUITE), "--trials", "3"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        n = 0
        while time.time() < deadline and n < 3:
            time.sleep(0.3)
            if (tmp_path / "k.db").exists():
                try:
                    n = len(Store(url).trials_frame())
                except Exception:  # the schema may be half-created this instant
                    n = 0
        assert n >= 3, "the eval wrote no trials"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    store = Store(url)
    df = store.trials_frame()
    (ev,) = store.list_evaluations()
    assert len(df) >= n and not ev.finished and ev.n_trials == len(df)
    assert df["scenario_id"].notna().all()


def test_evaluate_missing_does_only_what_is_not_there(suite3, tmp_path):
    from vgpa_cli.evaluation.protocol import evaluate_missing
    from vgpa_cli.scenarios.io import load_suite

    store = Store(f"sqlite:///{tmp_path / 'm.db'}")
    scen = load_suite(suite3)
    first = evaluate_missing(store, scen, str(suite3), 1, "state", baselines=["direct"],
                             progress=False)
    assert len(first) == 1 and store.get_evaluation(first[0]).n_trials == 3
    # the same request again evaluates nothing; another trial count is another evaluation
    assert evaluate_missing(store, scen, str(suite3), 1, "state", baselines=["direct"],
                            progress=False) == []
    again = evaluate_missing(store, scen, str(suite3), 2, "state",
                             baselines=["direct", "scripted-push"], progress=False)
    assert [store.get_evaluation(e).method for e in again] == ["direct", "scripted-push"]
    # an unfinished (killed) evaluation does not count as done
    ev = store.create_evaluation("scripted-push", str(suite3), "state", 3)
    assert ev and len(evaluate_missing(store, scen, str(suite3), 3, "state",
                                       baselines=["scripted-push"], progress=False)) == 1


def test_a_planners_search_time_is_recorded_apart_from_compute(suite3, tmp_path):
    """The oracle's planning search is not harvest time: `evaluate` records a controller's
    `search_time` as the trial's `search_time_s` and leaves it out of compute time."""
    from vgpa_cli.teachers.baselines import make_baseline
    from vgpa_cli.evaluation.protocol import evaluate

    class Searching:
        name = "oracle"

        def __init__(self):
            self.inner = make_baseline("direct")

        def begin_trial(self, env):
            self.search_time = 0.0
            self.inner.begin_trial(env)

        def act(self, env, obs):
            if self.search_time == 0.0:  # plans once, at the first step, for 0.2 s
                t0 = time.perf_counter()
                time.sleep(0.2)
                self.search_time = time.perf_counter() - t0
            return self.inner.act(env, obs)

    store = Store(f"sqlite:///{tmp_path / 's.db'}")
    scen = load_suite(suite3)
    plain = evaluate(make_baseline("direct"), scen, 1, "state", store, "direct",
                     suite=str(suite3), progress=False)
    searched = evaluate(Searching(), scen, 1, "state", store, "oracle", suite=str(suite3),
                        progress=False)
    df = store.trials_frame().set_index(["evaluation_id", "scenario_id"])
    assert df.loc[plain, "search_time_s"].isna().all()
    s = df.loc[searched]
    assert (s["search_time_s"] >= 0.2).all()
    assert (s["compute_time_s"] < 0.2).all()  # the sleep is in search time, not compute
    assert ((s["harvest_time_s"] - s["sim_time_s"] - s["compute_time_s"]).abs() < 1e-9).all()
    # the same trials otherwise: the search did not change what happened
    assert s["steps"].tolist() == df.loc[plain, "steps"].tolist()
    ev = store.get_evaluation(searched)
    assert ev.suite_hash and ev.suite_split == "test" and ev.shift == ""
    assert WorldConfig.from_dict(ev.world_config) == WorldConfig()


def test_evaluate_missing_knows_a_regenerated_suite_under_the_same_folder(suite3, tmp_path):
    import json

    from vgpa_cli.evaluation.protocol import evaluate_missing

    store = Store(f"sqlite:///{tmp_path / 'm.db'}")
    assert len(evaluate_missing(store, load_suite(suite3), str(suite3), 1, "state",
                                baselines=["direct"], progress=False)) == 1
    f = suite3 / "test-dense-000.json"
    doc = json.loads(f.read_text())
    doc["target"]["diameter"] -= 0.001
    f.write_text(json.dumps(doc))
    # same folder, other scenes: not evaluated yet
    again = evaluate_missing(store, load_suite(suite3), str(suite3), 1, "state",
                             baselines=["direct"], progress=False)
    assert len(again) == 1 and len({e.suite_hash for e in store.list_evaluations()}) == 2


def test_workers_run_the_same_trials_as_one_process(suite3, tmp_path):
    """`vgpa eval --workers 2` runs the scene × trial jobs in two forked workers: every trial
    keeps its own seed, so each outcome — success, failure reason, steps, simulated time, the
    shift's draw — is the one `--workers 1` gets; the trials are written in the same order,
    and the purpose is stored with the evaluation."""
    from typer.testing import CliRunner

    from vgpa_cli.cli.app import app
    from vgpa_cli.db.store import Store

    db = f"sqlite:///{tmp_path}/w.db"
    frames = []
    for workers in (1, 2):
        r = CliRunner().invoke(app, ["eval", "--baseline", "scripted-push", "--suite",
                                     str(suite3), "--trials", "2", "--perception", "camera",
                                     "--shift", "stem", "--workers", str(workers),
                                     "--purpose", f"test workers={workers}", "--db", db])
        assert r.exit_code == 0, r.output
    store = Store(db)
    evs = store.list_evaluations()
    assert [e.purpose for e in evs] == ["test workers=1", "test workers=2"]
    cols = ["scenario_id", "trial", "success", "failure_reason", "steps", "sim_time_s",
            "shift_sample"]
    one, two = (store.trials_frame([e.id])[cols].reset_index(drop=True) for e in evs)
    assert one.equals(two)
