"""Seed sweeps: every method's smoke epoch, skip/resume on restart, the local and Ray
backends, and the CLI's one-line errors."""

from __future__ import annotations

import importlib.util
import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.db.store import Store
from vgpa_cli.training.runner import create_run, train_run
from vgpa_cli.training.sweep import (
    find_existing, job_config, parse_methods, parse_seeds, plan_sweep, run_job, run_sweep,
)
from test_hac import interrupt_at  # tests/ is on sys.path under pytest

ONE_EPOCH = {"run": {"observer": "state", "epochs": 1}}
TWO_EPOCHS = {"run": {"observer": "state", "epochs": 2}}


def db(tmp_path):
    return f"sqlite:///{tmp_path / 'sweep.db'}"


def test_parse_seeds_and_methods():
    assert parse_seeds("0-2") == [0, 1, 2]
    assert parse_seeds("1-2,7,1") == [1, 2, 7]
    assert parse_methods("hac, vgpa,hac") == ["hac", "vgpa"]
    with pytest.raises(Exception, match="bad --seeds"):
        parse_seeds("2-0")
    with pytest.raises(Exception, match="unknown method"):
        parse_methods("vgpa,hax")


def test_plan_puts_seeds_outermost_and_paths_absolute(tmp_path):
    jobs = plan_sweep(["vgpa", "hac"], [0, 1], "smoke", "sqlite:///rel/x.db", tmp_path / "r",
                      ONE_EPOCH)
    assert [j.label for j in jobs] == ["vgpa s0", "hac s0", "vgpa s1", "hac s1"]
    assert jobs[0].db_url.startswith("sqlite:////") and jobs[0].overrides["run"]["scenarios"][0] == "/"


def test_every_method_trains_one_smoke_epoch_and_writes_rows(tmp_path):
    url = db(tmp_path)
    methods = ["vgpa", "no-vg", "no-paes", "hac", "flat"]
    for job in plan_sweep(methods, [0], "smoke", url, tmp_path / "runs", ONE_EPOCH):
        res = run_job(job)
        assert res.action == "started" and res.status == "FINISHED" and res.epochs_done == 1
    store = Store(url)
    ep = store.epochs_frame().set_index("method")
    assert sorted(ep.index) == sorted(methods)
    for m in methods:
        run = [r for r in store.list_runs() if r.method == m][0]
        assert len(store.episodes_frame(run.id)) == 3  # smoke: 3 episodes per epoch
        assert 0 <= ep.loc[m, "high_success"] <= 1 and 0 <= ep.loc[m, "low_success"] <= 1
    # the ablations are VGPA's loop with one switch: no-vg takes D = 0 guided episodes,
    # no-paes has no PAES schedule; VGPA at smoke's τ0 = 1 guides some episodes
    assert ep.loc["no-vg", "vg_episodes"] == 0 and ep.loc["vgpa", "vg_episodes"] > 0
    assert pd.isna(ep.loc["no-paes", "alpha_push"]) and pd.isna(ep.loc["hac", "alpha_push"])
    assert not pd.isna(ep.loc["vgpa", "alpha_push"])
    for option, modes in json.loads(ep.loc["no-paes", "extra"])["paes_modes"].items():
        assert modes["uniform"] == 0 and modes["guide"] == 0, option  # policy + N(0, σ²)
    # what the ablations do without is their name's, not a switch of their configs: the
    # stored configs differ in the method's name alone
    cfgs = {r.method: r.config for r in store.list_runs()}
    same = {k for k in cfgs["vgpa"] if cfgs["vgpa"][k] == cfgs["no-vg"][k]}
    assert set(cfgs["vgpa"]) - same == {"method"}
    assert {k for k in cfgs["vgpa"] if cfgs["vgpa"][k] != cfgs["no-paes"][k]} == {"method"}


def test_interrupted_sweep_restarted_runs_only_what_is_missing(tmp_path):
    url = db(tmp_path)
    jobs = plan_sweep(["hac"], [0, 1, 2], "smoke", url, tmp_path / "runs", TWO_EPOCHS)
    store = Store(url)
    # before the "crash": s0 finished, s1 killed in its second epoch, s2 not begun
    done = run_job(jobs[0])
    finished_rows = store.epochs_frame([done.run_id])
    killed = create_run(job_config(jobs[1]), store, tmp_path / "runs")
    with pytest.raises(KeyboardInterrupt):
        train_run(killed, store, hooks=interrupt_at(4))
    assert store.get_run(killed).status == "KILLED"
    n_runs = len(store.list_runs())

    seen = []
    results = run_sweep(jobs, workers=2, backend="local", on_done=seen.append)
    by = {r.seed: r for r in results}
    assert len(seen) == 3
    assert (by[0].action, by[0].run_id) == ("skipped", done.run_id)
    assert (by[1].action, by[1].run_id) == ("resumed", killed)
    assert by[2].action == "started"
    assert all(r.status == "FINISHED" and r.epochs_done == 2 for r in results)
    assert len(store.list_runs()) == n_runs + 1  # only the missing run was created
    # the finished run was not touched; the resumed one has every episode exactly once
    again = store.epochs_frame([done.run_id])
    assert again["created_at"].tolist() == finished_rows["created_at"].tolist()
    assert store.episodes_frame(killed)["episode"].tolist() == list(range(6))
    # a third time: nothing to do (in this process: no pool needed to skip)
    assert {run_job(j).action for j in jobs} == {"skipped"}


def test_a_changed_config_is_not_mistaken_for_a_finished_run(tmp_path):
    url = db(tmp_path)
    [job] = plan_sweep(["hac"], [0], "smoke", url, tmp_path / "runs", ONE_EPOCH)
    run_job(job)
    [other] = plan_sweep(["hac"], [0], "smoke", url, tmp_path / "runs",
                         {**ONE_EPOCH, "low": {"lr": 5e-4}})
    assert find_existing(Store(url), job_config(other)) is None


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed "
                    "(pip install 'vgpa[ray]')")
def test_ray_backend_on_a_local_instance(tmp_path):
    import ray
    url = db(tmp_path)
    jobs = plan_sweep(["hac", "flat"], [0], "smoke", url, tmp_path / "runs", ONE_EPOCH)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:  # one local instance for both sweeps (run_sweep leaves an instance it did not start)
        results = run_sweep(jobs, workers=2, backend="ray")
        assert sorted((r.method, r.action, r.status) for r in results) == [
            ("flat", "started", "FINISHED"), ("hac", "started", "FINISHED")]
        assert len(Store(url).epochs_frame()) == 2
        # the sweep resumes under Ray too: both found finished, nothing trains
        assert {r.action for r in run_sweep(jobs, workers=2, backend="ray")} == {"skipped"}
        assert ray.is_initialized()
    finally:
        ray.shutdown()


def test_cli_errors_are_one_line(tmp_path):
    r = CliRunner().invoke(app, ["sweep", "--methods", "vgpa,nope", "--db", db(tmp_path)])
    assert r.exit_code == 2 and "unknown method(s) nope" in r.output
    r = CliRunner().invoke(app, ["sweep", "--backend", "slurm", "--preset", "smoke",
                                 "--seeds", "0", "--methods", "hac", "--db", db(tmp_path)])
    assert r.exit_code == 2 and "unknown backend 'slurm'" in r.output


def test_cli_sweep_smoke(tmp_path):
    cfg = tmp_path / "one.json"
    cfg.write_text('{"epochs": 1, "observer": "state"}')
    args = ["sweep", "--methods", "hac", "--seeds", "0", "--preset", "smoke", "--config",
            str(cfg), "--runs-dir", str(tmp_path / "runs"), "--db", db(tmp_path)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "started" in r.output and "FINISHED" in r.output
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0 and "skipped" in r.output


def test_a_stored_config_without_a_newer_field_counts_as_its_default(tmp_path):
    """A run stored before `TrainConfig` gained a field matches a job whose value for it is
    the default (new fields default to the old behaviour), and not one that changes it."""
    url = db(tmp_path)
    [job] = plan_sweep(["vgpa"], [0], "smoke", url, tmp_path / "runs", ONE_EPOCH)
    cfg = job_config(job)
    old = json.loads(json.dumps(cfg.to_dict(), default=str))
    del old["curriculum"]["share"]  # as if stored before the field existed (its default)
    store = Store(url)
    rid = store.create_run("old", cfg.method, cfg.preset, old, cfg.seed, str(tmp_path))
    assert find_existing(store, cfg).id == rid
    assert find_existing(store, cfg.replace(curriculum={"share": 0.5})) is None
