"""`vgpa train`: a smoke run end to end, kill and resume, seed determinism, config errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import vgpa_cli  # noqa: F401
from vgpa_cli.cli.app import app
from vgpa_cli.db.store import Store
from vgpa_cli.errors import ConfigError, VgpaError
from vgpa_cli.methods.vgpa.algorithm1 import epsilon_at
from vgpa_cli.training.config import preset_config, read_config
from vgpa_cli.training.contract import Hooks
from vgpa_cli.training.methods import METHODS, TRAINED_NAMES, check_consistent
from vgpa_cli.training.runner import create_run, resume_run, start_run, train_run

pytestmark = pytest.mark.filterwarnings("ignore:observer 'noisy' unavailable")
SUITE = str(Path(__file__).resolve().parents[1] / "scenarios" / "train")


def smoke(epochs: int = 2, **over):
    return preset_config("smoke", **over, run={"scenarios": SUITE, "epochs": epochs})


def test_smoke_run_from_the_cli_writes_run_epochs_episodes(tmp_path):
    db = f"sqlite:///{tmp_path}/v.db"
    res = CliRunner().invoke(app, ["train", "--method", "vgpa", "--preset", "smoke", "--seed",
                                   "3", "--scenarios", SUITE, "--db", db, "--runs-dir",
                                   str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    store = Store(db)
    (run,) = store.list_runs()
    assert run.status == "FINISHED" and run.seed == 3 and run.method == "vgpa"
    assert run.config["seed"] == 3 and run.config["preset"] == "smoke"
    assert run.epochs_done == 2 and run.episodes_done == 6
    ep = store.epochs_frame([run.id])
    assert ep["epoch"].tolist() == [1, 2]
    for col in ("high_success", "low_success", "vg_episodes", "alpha_push", "s_grasp"):
        assert ep[col].notna().all()
    assert ep["episodes_total"].tolist() == [3, 6]
    assert ep["env_steps_total"].iloc[-1] == run.env_steps > 0
    eps = store.episodes_frame(run.id)
    assert eps["episode"].tolist() == list(range(6)) and eps["epoch"].tolist() == [1] * 3 + [2] * 3
    assert eps["steps"].sum() == run.env_steps
    assert eps["vision_guided"].sum() == ep["vg_episodes"].sum()
    ckpt = Path(run.run_dir) / "checkpoint"
    for f in ("low_push/low_model.zip", "low_push/low_buffer.npz", "low_grasp/low_model.zip",
              "low_grasp/low_buffer.npz", "diol.pt", "diol_buffer.npz", "best_actors.pt",
              "curriculum.pkl", "rng.pkl", "state.json"):
        assert (ckpt / f).is_file(), f
    # only the filled part of each 5000-slot HER buffer is written
    for sub in ("low_push", "low_grasp"):
        assert (ckpt / sub / "low_buffer.npz").stat().st_size < 5000 * 45 * 4
    assert json.loads((ckpt / "state.json").read_text())["epoch"] == 2


def test_killed_mid_epoch_then_resumed_continues_without_duplicates(tmp_path):
    store = Store(f"sqlite:///{tmp_path}/v.db")
    cfg = smoke(epochs=3)
    run_id = create_run(cfg, store, tmp_path / "runs")

    def kill(state):  # Ctrl-C in epoch 2, after its first episode
        if state.episode == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_run(run_id, store, hooks=Hooks(after_episode=kill))
    rec = store.get_run(run_id)
    assert rec.status == "KILLED" and rec.episodes_done == 4
    assert len(store.episodes_frame(run_id)) == 4  # epoch 2's first episode was written
    from vgpa_cli.methods.vgpa.build import build_agent
    from vgpa_cli.training.checkpoint import load_checkpoint
    saved = build_agent(cfg)
    state, _ = load_checkpoint(Path(rec.run_dir), saved.env_rng, saved.load_parts)
    buffers = [m.replay_buffer for m in saved.low.values()]
    assert state.epoch == 1 and state.episode == 3
    assert sum(rb.pos for rb in buffers) == state.env_steps  # each step in one option's buffer
    for rb in buffers:
        assert rb.pos == 0 or rb.ep_length[: rb.pos].min() > 0  # HER knows every episode
    assert sum(m.num_timesteps for m in saved.low.values()) == state.env_steps
    resume_run(run_id, store)
    rec = store.get_run(run_id)
    assert rec.status == "FINISHED" and rec.epochs_done == 3 and rec.episodes_done == 9
    assert store.epochs_frame([run_id])["epoch"].tolist() == [1, 2, 3]
    eps = store.episodes_frame(run_id)
    assert eps["episode"].tolist() == list(range(9))
    assert eps["epoch"].tolist() == [1] * 3 + [2] * 3 + [3] * 3
    assert store.epochs_frame([run_id])["episodes_total"].tolist() == [3, 6, 9]
    with pytest.raises(Exception, match="finished"):
        resume_run(run_id, store)


def test_same_seed_same_first_epoch(tmp_path):
    rows = []
    for k in range(2):
        store = Store(f"sqlite:///{tmp_path}/v{k}.db")
        rid = start_run(smoke(epochs=1, seed=5), store, tmp_path / f"runs{k}")
        e = store.epochs_frame([rid]).iloc[0]
        steps = store.episodes_frame(rid)["steps"].tolist()
        rows.append((e["high_success"], e["low_success"], e["vg_episodes"],
                     e["env_steps_total"], e["s_push"], e["s_grasp"], steps))
    assert rows[0] == rows[1]


def test_one_core_or_two_train_the_same_run(tmp_path, monkeypatch):
    """Algorithm 1 plays two episodes at a time (one in the loop's twin when there are two
    cores) and each episode draws only from its own seed: the same seed gives the same
    episodes, epoch rows and networks with one worker and with two, the low level and DIOL
    learning from the first episodes on."""
    import torch as th

    from vgpa_cli.methods.vgpa.build import build_agent
    from vgpa_cli.training.checkpoint import checkpoint_dir

    out = []
    for workers in (1, 2):
        monkeypatch.setenv("VGPA_WORKERS", str(workers))
        store = Store(f"sqlite:///{tmp_path}/w{workers}.db")
        cfg = smoke(epochs=2, seed=3).replace(low={"learning_starts": 20},
                                             run={"episodes_per_epoch": 5})
        rid = start_run(cfg, store, tmp_path / f"runs{workers}")
        epochs = store.epochs_frame([rid])[["epoch", "high_success", "low_success",
                                            "env_steps_total", "s_push", "s_grasp",
                                            "alpha_push", "alpha_grasp"]]
        episodes = store.episodes_frame(rid)[["episode", "success", "steps", "scenario_id"]]
        agent = build_agent(cfg)
        agent.load_parts(checkpoint_dir(tmp_path / f"runs{workers}" / store.get_run(rid).name))
        out.append((epochs.to_dict("records"), episodes.to_dict("records"),
                    [p.detach().clone() for j in (0, 1) for p in agent.low[j].policy.parameters()]
                    + [p.detach().clone() for p in agent.high.q1.parameters()]))
    (e1, ep1, w1), (e2, ep2, w2) = out
    assert ep1 == ep2 and e1 == e2
    assert len(w1) == len(w2) and all(th.equal(a, b) for a, b in zip(w1, w2))
    assert sum(r["steps"] for r in ep1) > 20  # past the warm-up: the updates ran


def resolve_config(preset, file, **overrides):
    return preset_config(preset, **{**read_config(file).train, **overrides})


def test_config_file_overrides_and_errors(tmp_path):
    from vgpa_cli.training.methods import resolve_settings

    toml = tmp_path / "c.toml"
    toml.write_text("[train.run]\nepochs = 7\n[train.low]\nnet = [64, 64]\n")
    cfg = resolve_config("smoke", toml, seed=2)
    assert (cfg.run.epochs, cfg.low.net, cfg.seed) == (7, (64, 64), 2)
    # a file of the flat fields before the parts reads the same; its `paes = false` is what
    # the method `no-paes` stands for, so it trains that method and refuses `vgpa`
    old = tmp_path / "old.toml"
    old.write_text("[train]\nepochs = 7\nlow_net = [64, 64]\npaes = false\n")
    assert resolve_config("smoke", old, seed=2) == cfg
    assert resolve_settings("no-paes", "smoke", old).train.run.epochs == 7
    with pytest.raises(VgpaError, match="that is method 'no-paes'"):
        resolve_settings("vgpa", "smoke", old)
    inline = resolve_config("smoke", '{"epochs": 4}')
    assert inline.run.epochs == 4
    js = tmp_path / "c.json"
    js.write_text(json.dumps({"epochs": 0}))
    with pytest.raises(ConfigError, match="epochs"):
        resolve_config("smoke", js)
    js.write_text(json.dumps({"no_such_field": 1}))
    with pytest.raises(ConfigError, match="unknown field 'no_such_field'"):
        resolve_config("smoke", js)
    js.write_text(json.dumps({"update_ratio": "fast"}))
    with pytest.raises(ConfigError, match="must be a number"):
        resolve_config("smoke", js)
    with pytest.raises(ConfigError, match="unknown preset"):
        preset_config("huge")
    assert epsilon_at(preset_config("default"), 1) == pytest.approx(0.5)
    assert epsilon_at(preset_config("default"), preset_config("default").run.epochs) == \
        pytest.approx(0.05)


def test_cli_user_errors_are_one_line(tmp_path):
    runner = CliRunner()
    db = f"sqlite:///{tmp_path}/v.db"
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    for args in (["--config", str(bad)], ["--method", "nope"], ["--preset", "huge"],
                 ["--resume", "99"], ["--scenarios", str(tmp_path / "none")]):
        res = runner.invoke(app, ["train", "--preset", "smoke", "--db", db, *args])
        assert res.exit_code == 2, (args, res.output)
        assert res.output.strip().startswith("error:") and len(res.output.strip().splitlines()) == 1


def test_controller_for_run_acts_greedily_from_the_checkpoint(tmp_path, suites):
    from vgpa_cli.evaluation.measure import run_greedy_trial
    from vgpa_cli.training.methods import controller_for_run
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv

    store = Store(f"sqlite:///{tmp_path}/v.db")
    rid = start_run(smoke(epochs=1), store, tmp_path / "runs")
    controller = controller_for_run(store.get_run(rid))
    scene = suites["test"][40]  # a dense scene: the high level must choose among options
    env = StrawberryHarvestEnv(scenarios=[scene], max_steps=30)
    first = run_greedy_trial(env, controller, scene, seed=1)
    again = run_greedy_trial(env, controller, scene, seed=1)
    assert first["steps"] == again["steps"] and first["n_options"] == again["n_options"] >= 1
    assert [o.option for o in first["options"]] == [o.option for o in again["options"]]
    with pytest.raises(Exception, match="unknown run id 99"):
        controller_for_run(store.get_run(99))


def test_sigterm_marks_the_run_killed_even_with_sigint_ignored(tmp_path):
    """A run started in the background by a script has SIGINT ignored (no job control), so
    only SIGTERM can stop it cleanly: it must end as KILLED, resumable, not stay RUNNING.
    The signal goes to the whole process group (`kill -- -PID`, as a shell's job control
    sends it), so the run's twin gets it too and must end without a traceback."""
    import os
    import signal
    import subprocess
    import sys
    import time

    url = f"sqlite:///{tmp_path / 't.db'}"
    cfg = tmp_path / "long.json"
    cfg.write_text('{"epochs": 200}')
    proc = subprocess.Popen(
        [sys.executable, "-m", "vgpa_cli.cli.app", "train", "--preset", "smoke", "--seed", "0",
         "--config", str(cfg), "--db", url, "--runs-dir", str(tmp_path / "runs")],
        stdout=subprocess.DEVNULL, stderr=(tmp_path / "stderr").open("w"),
        start_new_session=True, env=dict(os.environ, VGPA_WORKERS="2"),  # with its twin
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.time() + 120
        epochs = 0
        while time.time() < deadline and epochs < 1 and proc.poll() is None:
            time.sleep(0.3)
            try:
                runs = Store(url).list_runs()
                epochs = runs[0].epochs_done if runs else 0
            except Exception:  # the schema may be half-created this instant
                epochs = 0
        assert epochs >= 1, "the run wrote no epoch"
        proc.send_signal(signal.SIGINT)  # ignored, as in a background job
        time.sleep(1.0)
        assert proc.poll() is None
        os.killpg(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    (rec,) = Store(url).list_runs()
    assert rec.status == "KILLED" and 1 <= rec.epochs_done < 200
    assert os.path.isdir(rec.run_dir)
    assert "Traceback" not in (tmp_path / "stderr").read_text()


@pytest.mark.parametrize("name, method, push_goal", [("vgpa-dagger", "vgpa-dagger", "chain"),
                                                     ("vgpa-chain", "vgpa", "chain")])
def test_the_committed_configs_resolve(name, method, push_goal):
    """configs/*.toml (what issue 20's runs trained with) resolve for their method."""
    from vgpa_cli.training.methods import run_settings

    path = Path(__file__).resolve().parents[1] / "configs" / f"{name}.toml"
    cfg, world = run_settings(method, "default", path, seed=0)
    assert cfg.method == method and world.task.push_goal == push_goal
    if method == "vgpa-dagger":
        assert cfg.high.initiation_sets and cfg.high.returns == "option"
        assert cfg.start.imitation.teacher == "scripted"


ROW_CONFIGS = {"vgpa-dagger": "configs/vgpa-dagger.toml"}
"""The config file each reported Table I row of a method trained with; every other trained
method's rows trained on the plain defaults (and the preset)."""


@pytest.mark.parametrize("preset", ["smoke", "default"])
@pytest.mark.parametrize("name", TRAINED_NAMES)
def test_a_methods_name_alone_resolves_as_its_rows_config(name, preset):
    """`vgpa train --method M` and `vgpa train --method M --config <the file M's row trained
    with>` resolve to the same TrainConfig and world, compared as data, with the same
    sources; every setting the bare name changes is one its packaged file names."""
    from vgpa_cli.config import flatten
    from vgpa_cli.training.methods import _flat, resolve_settings

    bare = resolve_settings(name, preset, seed=0)
    root = Path(__file__).resolve().parents[1]
    row = ROW_CONFIGS.get(name)
    if row:
        filed = resolve_settings(name, preset, root / row, seed=0)
        assert filed.train.to_dict() == bare.train.to_dict()
        assert filed.world.to_dict() == bare.world.to_dict()
        assert filed.sources == bare.sources
    own = set(_flat(METHODS[name].train)) | {f"world.{k}" for k in flatten(METHODS[name].world)}
    assert {k for k, v in bare.sources.items() if v == "method"} <= own


def test_vgpa_daggers_settings_are_its_rows():
    """The bare name trains issue 20's row: three 256-unit layers, option returns, γ 0.99,
    initiation sets, the `chain` sub-goal, 40 DAgger iterations of 60 trials; a config file
    and the flags go on top, each named (by its part) as the source of what it changed."""
    from vgpa_cli.training.methods import differences, resolve_settings

    s = resolve_settings("vgpa-dagger", "default", seed=2)
    t = s.train
    assert (t.low.net, t.high.gamma, t.high.returns, t.high.initiation_sets) == (
        (256, 256, 256), 0.99, "option", True)
    im = t.start.imitation
    assert (im.teacher, im.iterations, im.trials, t.run.epochs) == ("scripted", 40, 60, 100)
    assert s.world.task.push_goal == "chain"
    assert s.sources == {"seed": "flag", "low.net": "method", "high.gamma": "method",
                         "high.returns": "method", "high.initiation_sets": "method",
                         "start.imitation.teacher": "method", "low.learns": "method",
                         "curriculum.enabled": "method", "world.task.push_goal": "method"}
    o = resolve_settings("vgpa-dagger", "smoke",
                         '{"high": {"gamma": 0.95}, "run": {"epochs": 3}, "world": {"task": '
                         '{"push_goal": "band"}}}', seed=0)
    assert o.sources["run.epochs"] == "file" and o.sources["low.net"] == "method"
    assert o.sources["run.max_steps"] == "preset" and "high.gamma" not in o.sources
    assert o.world.task.push_goal == "band" and "world.task.push_goal" not in o.sources
    rows = differences(o.train.to_dict(), o.world.to_dict(), o.sources)
    assert [r[0] for r in rows][:2] == ["run.n_scenarios", "run.validation_scenes"]
    assert ("low.net", (256, 256, 256), "method") in rows


def test_every_packaged_method_file_is_a_method_and_consistent_with_itself():
    """One file per method (`vgpa_cli/data/methods/`), each the record of the method of its
    name: a trained method's own settings resolve without contradicting what its name stands
    for, on every preset."""
    from vgpa_cli.training.methods import ORDER, method_path, resolve_settings

    files = {p.stem for p in method_path("x").parent.glob("*.toml")}
    assert files == set(ORDER) == set(METHODS)
    for m in METHODS.values():
        if m.kind == "trained":
            for preset in ("smoke", "default", "paper"):
                check_consistent(resolve_settings(m.name, preset, seed=0).train)


@pytest.mark.parametrize("name", TRAINED_NAMES)
def test_every_trained_method_trains_on_the_smoke_preset(tmp_path, name):
    """`vgpa train --method M --preset smoke` exits 0 for every trained method, and prints,
    before it starts, the settings that differ from the defaults with their sources;
    `vgpa runs show` prints the same for the stored run."""
    db = f"sqlite:///{tmp_path}/d.db"
    res = CliRunner().invoke(app, ["train", "--method", name, "--preset", "smoke", "--seed",
                                   "0", "--scenarios", SUITE, "--db", db, "--runs-dir",
                                   str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    (rec,) = Store(db).list_runs()
    assert rec.status == "FINISHED" and rec.method == name
    assert rec.settings_from["run.epochs"] == "preset"
    assert res.output.index("settings that differ") < res.output.index(f"run {rec.id}:")
    shown = CliRunner().invoke(app, ["runs", "show", str(rec.id), "--db", db]).output
    for key, source in rec.settings_from.items():
        assert any(line.split()[:1] == [key] and line.split()[-1] == source
                   for line in shown.splitlines()), (key, shown)
    if name == "vgpa-dagger":
        assert rec.world_config["task"]["push_goal"] == "chain"
        assert "world.task.push_goal" in res.output


def test_dagger_rolls_out_again_until_its_first_labels_and_then_says_so_in_one_line(
        tmp_path, monkeypatch):
    """A first DAgger iteration whose trials began no option (a few trials on scenes with
    nothing in the grasp's way, say) rolls out again; one that never labels is one error
    line and exit 2, the run FAILED."""
    import numpy as np

    from vgpa_cli.methods.imitation import dagger as D

    calls = []

    def never(learner, beta, labels):
        calls.append(beta)
        return 0

    with pytest.raises(VgpaError, match="labelled no step in 20 rounds"):
        D.dagger(None, never, epochs=1, batch_size=4, rng=np.random.default_rng(0),
                 iterations=2)
    assert len(calls) == D.FIRST_ROUNDS

    monkeypatch.setattr(D, "push_rollout", lambda *a, **k: never)
    db = f"sqlite:///{tmp_path}/d.db"
    res = CliRunner().invoke(app, ["train", "--method", "vgpa-dagger", "--preset", "smoke",
                                   "--scenarios", SUITE, "--db", db, "--runs-dir",
                                   str(tmp_path / "runs")])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines()[-1].startswith(
        "error: DAgger's first rollouts labelled no step")
    assert "Traceback" not in res.output
    assert [r.status for r in Store(db).list_runs()] == ["FAILED"]
