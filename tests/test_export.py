"""`vgpa export`: the hierarchy as ONNX (equal to torch), interface.json (schema-valid, derived
from the code, its termination tests equal to the env's), the round trip through the env (the
ONNX policy harvests where the torch one does), the CLI's errors, the shipped policy."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import zipfile
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import torch as th

ort = pytest.importorskip(
    "onnxruntime", reason="the export extra is not installed (pip install -e '.[export]'): "
    "no onnxruntime to check the ONNX files with")

from typer.testing import CliRunner  # noqa: E402

from tests.conftest import beneath_obstacle, make_scenario  # noqa: E402
from vgpa_cli.teachers.baselines import make_baseline  # noqa: E402
from vgpa_cli.policy.observation import (  # noqa: E402
    GOAL_SCALE, OBS_SCALE, high_level_obs, scale_obs,
)
from vgpa_cli.methods.vgpa.pretrained import (  # noqa: E402
    SHIPPED_FILES, load_pretrained, load_pretrained_controller,
)
from vgpa_cli.cli.app import app  # noqa: E402
from vgpa_cli.config import WorldConfig  # noqa: E402
from vgpa_cli.db.store import Store  # noqa: E402
from vgpa_cli.envs import rewards as R  # noqa: E402
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv  # noqa: E402
from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT  # noqa: E402
from vgpa_cli.evaluation.protocol import run_trial, trial_seed  # noqa: E402
from vgpa_cli.export import interface as I  # noqa: E402
from vgpa_cli.export import networks as N  # noqa: E402
from vgpa_cli.export.bundle import export_policy, policy_of_run  # noqa: E402
from vgpa_cli.policy.onnx_runtime import OnnxController, option_reached  # noqa: E402
from vgpa_cli.export.ship import portable_path, row_summary, ship_run  # noqa: E402
from vgpa_cli.scenarios.io import write_scenario  # noqa: E402
from vgpa_cli.training.methods import method_config  # noqa: E402
from vgpa_cli.training.runner import start_run  # noqa: E402

RISE_START_Z = 0.86
"""The cup starts 4.5 cm beneath the target's centre (at z ≈ 0.905), centred under it: the
policy must rise straight, stay upright and stop with the target in the cup."""
RISE_TRAINING = dict(
    run={"epochs": 20, "episodes_per_epoch": 10, "max_steps": 30, "observer": "state",
         "n_scenarios": 1, "validation_scenes": 1},
    low={"grasp_cap": 30, "update_ratio": 2.0, "net": [64, 64]},
    high={"update_ratio": 0.5}, curriculum={"share": 0.8})
"""A smoke run trained on that one scene for ~30 s: enough for a greedy harvest there
(measured 6 of 6 trials), so the round trip is a real harvest, not a fixed-point check."""


ZERO = {"high": 0.0, "push": 0.0, "grasp": 0.0}
NO_CHECK = N.Comparison(1, ZERO, ZERO, 1, False, 1.0)
"""A check result for building an interface without exporting."""


@pytest.fixture(scope="module")
def rise(tmp_path_factory):
    """(store, run record, scene): a VGPA run that learnt to harvest the hand-built scene."""
    root = tmp_path_factory.mktemp("export")
    scene = dataclasses.replace(make_scenario(start=(0.0, 0.0, RISE_START_Z), sid="hand-rise"),
                                suite="train")
    write_scenario(scene, root / "suite")
    store = Store(f"sqlite:///{root / 'runs.db'}")
    cfg = method_config("vgpa", "smoke", **{
        **RISE_TRAINING, "run": {**RISE_TRAINING["run"], "scenarios": str(root / "suite")}})
    run_id = start_run(cfg, store, root / "runs")
    return store, store.get_run(run_id), scene


@pytest.fixture(scope="module")
def shippable(rise, tmp_path_factory):
    """(store, record, scene): the rise run as one that may ship — its code version a
    commit's (as on a clean checkout), its test row measured (the scene as a held-out suite,
    × 3 trials through the camera)."""
    import sqlite3

    store, record, scene = rise
    suite = tmp_path_factory.mktemp("heldout") / "suite"
    write_scenario(dataclasses.replace(scene, suite="test"), suite)
    res = CliRunner().invoke(app, ["eval", "--run", str(record.id), "--suite", str(suite),
                                   "--trials", "3", "--perception", "camera", "--db",
                                   store.url])
    assert res.exit_code == 0, res.output
    con = sqlite3.connect(store.url.removeprefix("sqlite:///"))
    con.execute("UPDATE runs SET code_version = '0.1.0+g0123456789ab' WHERE id = ?",
                (record.id,))
    con.commit()
    con.close()
    return store, store.get_run(record.id), scene, suite


@pytest.fixture(scope="module")
def exported(rise, tmp_path_factory):
    _, record, _ = rise
    out = tmp_path_factory.mktemp("onnx")
    return export_policy(policy_of_run(record), out)


def test_onnx_equals_torch_on_1000_random_inputs(rise, exported):
    _, record, _ = rise
    controller = policy_of_run(record).controller()
    check = N.compare(controller, {k: exported.files[k] for k in N.NETWORKS}, n=1000, seed=1)
    print("max |onnxruntime − torch|:", check.max_abs_error, check.allowance_used)
    assert set(check.max_abs_error) == {"high", "push", "grasp"}
    assert check.ok and check.same_option == 1000
    assert all(e <= 1e-5 for e in check.max_abs_error.values()), check
    # one input at a time, as the controller acts (DIOL.values, actor_action): torch's own
    # batch-of-one rounding differs by ulps, so values agree to 1e-6 relative, actions
    # (bounded by tanh) to 1e-5, and the chosen option is the same
    inputs = N.random_inputs(1000, seed=2)
    sessions = {k: N.session(exported.files[k]) for k in N.NETWORKS}
    scaled = scale_obs({"observation": inputs["observation"],
                        "desired_goal": inputs["desired_goal"],
                        "achieved_goal": inputs["desired_goal"]})
    state = high_level_obs(scaled["observation"])
    for i in range(len(state)):
        obs, goal = inputs["observation"][i:i + 1], inputs["goal"][i:i + 1]
        values, option = sessions["high"].run(None, {"observation": obs, "goal": goal})
        ref = controller.high.values(state[i], inputs["goal"][i])
        np.testing.assert_allclose(values[0], ref, rtol=1e-6, atol=1e-6)
        assert option[0] == controller.high.greedy(state[i], inputs["goal"][i])
        for o, name in enumerate(R.OPTION_NAMES):
            (action,) = sessions[name].run(None, {
                "observation": obs, "desired_goal": inputs["desired_goal"][i:i + 1]})
            ref = controller.actors[o]({k: v[i:i + 1] for k, v in scaled.items()})
            assert np.max(np.abs(action[0] - ref)) <= 1e-5
    # the export measured itself the same way and wrote it down
    ver = json.loads(exported.files["interface"].read_text())["verification"]
    assert ver["inputs"] == 1000 and (ver["atol"], ver["rtol"]) == (N.ATOL, N.RTOL)
    assert all(v <= 1e-5 for v in ver["max_abs_error"].values())
    assert all(v <= 1 for v in ver["allowance_used"].values())
    assert ver["decision"]["same_option"] == 1000


def test_the_check_is_allclose_and_the_decision_exact():
    """`Comparison`: a network passes within atol + rtol·|b| (a value of 400 may differ by
    a few float32 spacings, 1e-5 near zero may not), and π^H passes only if it picks torch's
    option on every input; a failure is one line naming what disagrees."""
    ok = N.Comparison(1000, {"high": 1.2e-4, "push": 8e-6, "grasp": 1e-6},
                      {"high": 0.08, "push": 0.25, "grasp": 0.09}, 1000, True, 1.0)
    assert ok.ok and ok.to_dict()["atol"] == 2.0 ** -16
    assert 1.2e-4 <= N.ATOL + N.RTOL * 400 and 1e-4 > N.ATOL + N.RTOL * 1e-3
    bad = dataclasses.replace(ok, allowance_used={**ok.allowance_used, "high": 2.5},
                              same_option=998)
    line = bad.failure()
    assert not bad.ok and "\n" not in line
    assert "high 0.00012 (2.5× the allowance)" in line and "on 2 of 1000 inputs" in line
    values = np.array([[1.0, 2.0], [3.0, 2.0]])
    avail = np.array([[True, False], [True, True]])
    assert np.argmax(np.where(avail, values, -np.inf), axis=1).tolist() == [0, 0]


def test_graph_inputs_are_unscaled_and_as_the_interface_says(rise, exported):
    """The graphs' input and output names and widths are interface.json's; the scales are
    inside: the graph on raw env units equals the actor on `scale_obs`-scaled inputs."""
    doc = json.loads(exported.files["interface"].read_text())
    for name, spec in doc["networks"].items():
        sess = ort.InferenceSession(str(exported.folder / spec["file"]))
        got = [(i.name, i.shape[1:] if len(i.shape) > 1 else []) for i in sess.get_inputs()]
        assert got == [(i["name"], i["shape"][1:]) for i in spec["inputs"]]
        assert [o.name for o in sess.get_outputs()] == [o["name"] for o in spec["outputs"]]
    _, record, _ = rise
    model = policy_of_run(record).controller().actors[R.GRASP].__self__
    obs = N.random_inputs(5, seed=3)
    sess = N.session(exported.files["grasp"])
    (onnx_action,) = sess.run(None, {"observation": obs["observation"],
                                     "desired_goal": obs["desired_goal"]})
    import torch as th
    with th.no_grad():
        torch_action = model.actor({
            "observation": th.as_tensor(obs["observation"] * OBS_SCALE),
            "desired_goal": th.as_tensor(obs["desired_goal"] * GOAL_SCALE)}).numpy()
    np.testing.assert_allclose(onnx_action, torch_action, atol=1e-5)
    # and the high level's `option` output is the argmax of its values
    sess = N.session(exported.files["high"])
    values, option = sess.run(None, {"observation": obs["observation"], "goal": obs["goal"]})
    assert (option == values.argmax(axis=1)).all()


def test_interface_is_schema_valid_and_derived_from_the_code(rise, exported):
    _, record, _ = rise
    doc = json.loads(exported.files["interface"].read_text())
    I.validate_interface(doc)
    world = WorldConfig.from_dict(record.world_config)
    slots = {s["name"]: s for s in doc["observation"]["slots"]}
    assert set(slots) == set(OBS_LAYOUT) and doc["observation"]["dim"] == OBS_DIM
    for name, sl in OBS_LAYOUT.items():
        s = slots[name]
        assert (s["start"], s["stop"]) == (sl.start, sl.stop)
        assert s["unit"] and s["frame"] and len(s["components"]) == sl.stop - sl.start
        assert s["scale"] == [float(v) for v in OBS_SCALE[sl]]
    assert "relative to the perceived target centre" in slots["ee_minus_target"]["frame"]
    assert doc["goal"]["desired"] == {
        n: [float(v) for v in R.desired_goal(o, world.task)] for o, n in enumerate(R.OPTION_NAMES)}
    lim = doc["action"]["limits"]
    assert (lim["per_step_translation_m"], lim["per_step_rotation_deg"]) == (0.010, 3.0)
    assert [c["name"] for c in doc["action"]["components"]] == ["dx", "dy", "dz", "droll",
                                                                "dpitch"]
    assert doc["action"]["range"] == [-1.0, 1.0]
    assert doc["control"]["rate_hz"] == pytest.approx(24.0)
    assert doc["control"]["substeps"] == 10
    assert doc["control"]["physics_time_step_s"] == pytest.approx(1 / 240)
    push, grasp = doc["options"]
    assert (push["name"], push["cap_steps"]) == ("push", record.config["low"]["push_cap"])
    assert (grasp["name"], grasp["cap_steps"]) == ("grasp", record.config["low"]["grasp_cap"])
    eq8 = push["termination"]["all"][0]
    assert (eq8["measure"], eq8["min"], eq8["max"]) == ("abs_x", 0.040, 0.045)
    assert eq8["requires"] == "handled_present"
    assert grasp["termination"]["all"][0]["max"] == 0.010
    tilt = grasp["termination"]["all"][2]
    assert tilt["measure"] == "tilt" and tilt["max"] == pytest.approx(math.radians(10))
    stay = grasp["termination"]["all"][1]
    assert (stay["slot"], stay["max"]) == ("target_displacement", 0.010)
    hl = doc["high_level"]
    assert hl["ask"] == [0.0, 1.0] and "option" in hl["ignored_slots"]
    assert doc["policy"]["run"] == record.name
    # a broken document is refused
    bad = json.loads(json.dumps(doc))
    del bad["observation"]["slots"][0]["unit"]
    with pytest.raises(jsonschema.ValidationError):
        I.validate_interface(bad)
    bad = json.loads(json.dumps(doc))
    bad["options"][0]["termination"]["all"][0]["measure"] = "guess"
    with pytest.raises(jsonschema.ValidationError):
        I.validate_interface(bad)


def test_interface_follows_the_world_it_is_given(rise):
    """Nothing is typed twice: another world's limits, band and offset measure show up."""
    _, record, _ = rise
    policy = dataclasses.replace(policy_of_run(record), world=WorldConfig.from_dict({
        "action": {"max_translation": 0.02, "max_rotation_deg": 5.0},
        "physics": {"substeps": 5},
        "task": {"push_band": [0.05, 0.06], "push_offset": "lateral", "stay_put": 0.02}}))
    doc = I.build_interface(policy, NO_CHECK, {})
    I.validate_interface(doc)
    assert doc["action"]["limits"]["per_step_translation_m"] == 0.02
    assert doc["action"]["components"][3]["per_step_at_1"] == pytest.approx(math.radians(5))
    assert doc["control"]["rate_hz"] == pytest.approx(48.0)
    eq8 = doc["options"][0]["termination"]["all"][0]
    assert (eq8["measure"], eq8["min"], eq8["max"]) == ("horizontal_norm", 0.05, 0.06)
    assert doc["options"][0]["termination"]["all"][1]["max"] == 0.02
    assert doc["goal"]["desired"]["push"][R.I_OFFSET] == pytest.approx(0.055)


@pytest.mark.parametrize("push_goal", ["band", "chain"])
def test_initiation_sets_in_the_interface_equal_the_envs(rise, push_goal):
    """A run trained with `initiation_sets` exports them (`high_level.initiation`, schema
    valid), and the interface's test equals `available_options` on random observations
    (obstacles scattered about the ROI's edges) and at hand-worked edges; without it the key
    is absent and π^H's argmax is the choice."""
    from vgpa_cli.policy.observation import available_options
    from vgpa_cli.policy.onnx_runtime import _initiation_holds
    _, record, _ = rise
    world = WorldConfig.from_dict({"task": {"push_goal": push_goal}})
    base = policy_of_run(record)
    from vgpa_cli.export.bundle import readme
    plain = I.build_interface(base, NO_CHECK, {})
    assert "initiation" not in plain["high_level"] and "initiation sets" not in readme(plain)
    policy = dataclasses.replace(base, world=world,
                                 config={**base.config, "high": {**base.config["high"],
                                                                 "initiation_sets": True}})
    doc = I.build_interface(policy, NO_CHECK, {})
    I.validate_interface(doc)
    assert "initiation sets: push is available when" in readme(doc)
    spec = doc["high_level"]["initiation"]
    slots = {s["name"]: slice(s["start"], s["stop"]) for s in doc["observation"]["slots"]}
    task = world.task
    radius = task.chain_clear if push_goal == "chain" else task.roi_radius
    assert spec["push"]["any_obstacle"]["horizontal_norm_max"] == pytest.approx(radius)
    rng = np.random.default_rng(3)
    sl = OBS_LAYOUT["obstacles_minus_target"]
    seen = set()
    for _ in range(2000):
        obs = rng.normal(size=OBS_DIM).astype(np.float32)
        ob = np.zeros(sl.stop - sl.start, np.float32)
        for k in range(len(ob) // 4):
            r, a = rng.uniform(0.0, 1.6 * task.roi_radius), rng.uniform(0, 2 * math.pi)
            ob[4 * k: 4 * k + 4] = (r * math.cos(a), r * math.sin(a),
                                    rng.uniform(-1.5 * task.roi_below, 1.5 * task.roi_above),
                                    float(rng.random() < 0.5))
        obs[sl] = ob
        want = available_options(obs, task)
        got = [_initiation_holds(spec[n], obs, slots) for n in R.OPTION_NAMES]
        assert got == [bool(v) for v in want]
        seen.add(bool(want[0]))
    assert seen == {True, False}
    edge = np.zeros(OBS_DIM, np.float32)  # one present obstacle on the x axis
    for x, present, open_ in [(radius - 1e-4, 1.0, True), (radius + 1e-4, 1.0, False),
                              (0.0, 0.0, False)]:
        edge[sl.start: sl.start + 4] = (x, 0.0, 0.0, present)
        assert _initiation_holds(spec["push"], edge, slots) is open_
        assert bool(available_options(edge, task)[0]) is open_


@pytest.mark.parametrize("push_offset", ["x", "lateral", "chain"])
def test_termination_tests_equal_the_envs_along_scripted_trials(rise, push_offset):
    """interface.json's tests, on the observation vector alone, give the env's own
    `perceived_reached()` at every step of scripted push-then-grasp trials, reached pushes
    and the final capture included — for Eq. 8 by either measure, and for the `chain` box."""
    _, record, _ = rise
    task = ({"push_goal": "chain"} if push_offset == "chain" else {"push_offset": push_offset})
    world = WorldConfig.from_dict({"task": task})
    doc = I.build_interface(dataclasses.replace(policy_of_run(record), world=world),
                            NO_CHECK, {})
    seen = {(o, r) for o in (R.PUSH, R.GRASP) for r in (True, False)}
    met = set()
    for offset in (0.0, 0.004):
        scene = make_scenario(obstacles=(beneath_obstacle(offset_x=offset),), sid=f"b{offset}")
        env = StrawberryHarvestEnv([scene], world_config=world)
        ctl = make_baseline("scripted-push")
        obs, _ = env.reset(seed=trial_seed(scene, 0), options={"scenario": scene})
        ctl.begin_trial(env)
        while True:
            obs, _, term, trunc, info = env.step(ctl.act(env, obs))
            want = env.perceived_reached()
            assert option_reached(doc, env.option, obs["observation"]) == want, env.world.step_count
            met.add((env.option, want))
            if term or trunc:
                break
        assert info["harvest_success"]
        env.close()
    assert met == seen  # both options' tests were seen to hold and to fail


def test_round_trip_the_onnx_policy_harvests_where_torch_does(rise, exported):
    """Export, then run the ONNX files through the env with `OnnxController` (interface.json
    and onnxruntime only): on the trials where the torch controller harvests, the ONNX one
    harvests too, with the same actions step by step and the same options."""
    _, record, scene = rise
    torch_ctl = policy_of_run(record).controller()
    onnx_ctl = OnnxController.from_folder(exported.folder)
    env = StrawberryHarvestEnv([scene], world_config=record.world_config)
    harvested = 0
    for k in range(3):
        torch_actions, onnx_actions = Recorder(torch_ctl), Recorder(onnx_ctl)
        a = run_trial(env, torch_actions, scene, k)
        b = run_trial(env, onnx_actions, scene, k)
        assert (a.success, a.failure_reason, a.steps) == (b.success, b.failure_reason, b.steps)
        assert [(o.option, o.steps) for o in torch_ctl.options] == \
            [(o.option, o.steps) for o in onnx_ctl.options]
        np.testing.assert_allclose(np.array(onnx_actions.actions),
                                   np.array(torch_actions.actions), atol=1e-5)
        assert torch_actions.start_gap > 0.03  # the cup started well below the target
        harvested += a.success
    env.close()
    print(f"round trip: {harvested} of 3 trials harvested by both")
    assert harvested >= 1, "the torch policy harvested no trial: the round trip shows nothing"


@dataclasses.dataclass
class Recorder:
    """A controller that remembers its actions (and how far the cup started from the
    target)."""

    inner: object
    actions: list = dataclasses.field(default_factory=list)
    start_gap: float = 0.0

    @property
    def name(self) -> str:
        return self.inner.name

    def begin_trial(self, env) -> None:
        self.actions = []
        self.start_gap = float(np.linalg.norm(env.world_state.ee - env.world_state.target.position))
        self.inner.begin_trial(env)

    def act(self, env, obs):
        action = self.inner.act(env, obs)
        self.actions.append(np.asarray(action, dtype=np.float64).copy())
        return action


def test_cli_export_writes_the_folder(rise, tmp_path):
    store, record, _ = rise
    out = tmp_path / "exp"
    res = CliRunner().invoke(app, ["export", "--run", str(record.id), "--out", str(out),
                                   "--db", store.url])
    assert res.exit_code == 0, res.output
    assert {p.name for p in out.iterdir()} == {"pi_high.onnx", "pi_push.onnx", "pi_grasp.onnx",
                                               "interface.json", "README.md"}
    readme = (out / "README.md").read_text()
    assert "24 Hz" in readme and "10 mm" in readme and "pi_high.onnx" in readme
    I.validate_interface(json.loads((out / "interface.json").read_text()))


def test_cli_export_errors_are_one_line(rise, tmp_path):
    store, record, _ = rise
    runner = CliRunner()
    hac = store.create_run("hac-fake", "hac", "smoke", {"method": "hac"}, 0, str(tmp_path / "h"))
    flat = store.create_run("flat-fake", "flat", "smoke", {"method": "flat"}, 0,
                            str(tmp_path / "f"))
    empty = store.create_run("vgpa-empty", "vgpa", "smoke", record.config, 0,
                             str(tmp_path / "v"))
    cases = [
        (["--run", "999"], "unknown run id 999"),
        (["--run", str(hac)], "only VGPA's hierarchy is exportable"),
        (["--run", str(flat)], "only VGPA's hierarchy is exportable"),
        (["--run", str(empty)], "no trained policy to export"),
        ([], "give exactly one of --run RUN_ID or --pretrained"),
        (["--run", str(record.id), "--pretrained"], "give exactly one of"),
        (["--pretrained", "--ship"], "--ship makes the shipped policy from a run"),
    ]
    for args, message in cases:
        res = runner.invoke(app, ["export", *args, "--out", str(tmp_path / "o"),
                                  "--db", store.url])
        assert res.exit_code == 2, (args, res.output)
        lines = [ln for ln in res.output.strip().splitlines() if ln]
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], \
            (args, res.output)


def test_ship_then_pretrained(shippable, tmp_path, monkeypatch):
    """A run shipped as package data holds only the policy files, config, world and meta;
    it loads back as the same controller, `--pretrained` exports it, and an absent one is a
    one-line error."""
    import vgpa_cli.methods.vgpa.pretrained as P

    store, record, scene, _ = shippable
    dest = tmp_path / "pretrained"
    written = ship_run(record, dest, store=store)
    files = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert files == sorted(SHIPPED_FILES) == sorted(str(p.relative_to(dest)) for p in written)
    assert not list(dest.rglob("*buffer*"))
    # what acting reads only: the actors without critics or optimisers, DIOL's two nets
    for sub in ("low_push", "low_grasp"):
        with zipfile.ZipFile(dest / sub / "low_model.zip") as z:
            assert not [n for n in z.namelist() if "optimizer" in n]
            keys = th.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
        assert keys and all(k.startswith("actor.") for k in keys)
        full = Path(record.run_dir) / "checkpoint" / sub / "low_model.zip"
        assert (dest / sub / "low_model.zip").stat().st_size < full.stat().st_size / 2
    assert set(th.load(dest / "diol.pt", weights_only=False)) == {"q1", "q2"}
    meta = json.loads((dest / "meta.json").read_text())
    assert (meta["run"], meta["method"], meta["seed"]) == (record.name, "vgpa", record.seed)
    assert meta["code_version"] == record.code_version == "0.1.0+g0123456789ab"
    assert meta["figures"]["validation"]["epochs"] == 10
    row = meta["test_row"]  # the camera row on the held-out scene × 3, every trial kept
    assert (row["perception"], row["trials_per_scene"], row["suite_split"]) == (
        "camera", 3, "test")
    assert len(row["outcomes"]) == row["trials"] == 3
    assert {k: row[k] for k in ("trials", "successes", "success", "success_by_level")} == \
        row_summary(row["outcomes"])
    assert row["command"].startswith("vgpa eval --pretrained --suite ")
    shipped = load_pretrained(dest)
    assert shipped.world == WorldConfig.from_dict(record.world_config)
    assert shipped.config == record.config
    # the shipped controller acts as the run's
    ours, theirs = load_pretrained_controller(dest), policy_of_run(record).controller()
    env = StrawberryHarvestEnv([scene], world_config=record.world_config)
    a, b = run_trial(env, ours, scene, 0), run_trial(env, theirs, scene, 0)
    assert (a.success, a.steps) == (b.success, b.steps)
    env.close()
    # shipping twice needs --force
    runner = CliRunner()
    res = runner.invoke(app, ["export", "--run", str(record.id), "--ship", "--out", str(dest),
                              "--db", store.url])
    assert res.exit_code == 2 and "--force" in res.output
    res = runner.invoke(app, ["export", "--run", str(record.id), "--ship", "--force",
                              "--out", str(dest), "--db", store.url])
    assert res.exit_code == 0, res.output
    # --pretrained exports what is shipped
    monkeypatch.setattr(P, "pretrained_dir", lambda: dest)
    res = runner.invoke(app, ["export", "--pretrained", "--out", str(tmp_path / "onnx")])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "onnx" / "interface.json").read_text())
    assert doc["policy"]["run"] == record.name
    # and with nothing shipped it says so in one line
    monkeypatch.setattr(P, "pretrained_dir", lambda: tmp_path / "nothing")
    res = runner.invoke(app, ["export", "--pretrained", "--out", str(tmp_path / "onnx2")])
    assert res.exit_code == 2
    assert res.output.startswith("error: this installation ships no pretrained policy")
    assert len(res.output.strip().splitlines()) == 1


def test_ship_refuses_uncommitted_code_and_a_run_without_its_test_row(rise, tmp_path):
    """A shipped policy is trained from a committed tree and carries its test row: a run of
    a dirty tree, or one never evaluated through the camera on the held-out suite × 3, is
    one line and exit 2."""
    store, record, _ = rise
    from vgpa_cli.errors import VgpaError

    for version, said in (("0.1.0+g0123456789ab.dirty", "uncommitted code"),
                          ("0.1.0", "no git checkout")):
        with pytest.raises(VgpaError, match=said):
            ship_run(dataclasses.replace(record, code_version=version), tmp_path / "a", store)
    fresh = Store(f"sqlite:///{tmp_path / 'fresh.db'}")
    with pytest.raises(VgpaError, match="no finished evaluation to ship as its test row"):
        ship_run(dataclasses.replace(record, code_version="0.1.0+gabc"), tmp_path / "b", fresh)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_shipped_config_carries_no_absolute_path_of_the_training_machine(tmp_path):
    root = tmp_path / "project"
    assert portable_path(str(root / "scenarios" / "train"), root) == "scenarios/train"
    assert portable_path("scenarios/train", root) == "scenarios/train"
    assert portable_path("/elsewhere/suite", root) == "/elsewhere/suite"  # not below: kept
    assert portable_path("", root) == ""


def test_eval_and_render_pretrained(shippable, tmp_path, monkeypatch):
    """`vgpa eval --pretrained` evaluates the shipped policy like a run, in the world it
    trained in, as its own Table I row `vgpa[pretrained]`; `vgpa render --pretrained` too."""
    import vgpa_cli.methods.vgpa.pretrained as P

    store, record, scene, _ = shippable
    dest = tmp_path / "pretrained"
    ship_run(record, dest, store=store)
    monkeypatch.setattr(P, "pretrained_dir", lambda: dest)
    suite = tmp_path / "suite"
    write_scenario(dataclasses.replace(scene, suite="test"), suite)
    url = f"sqlite:///{tmp_path / 'p.db'}"
    runner = CliRunner()
    res = runner.invoke(app, ["eval", "--pretrained", "--suite", str(suite), "--trials", "2",
                              "--db", url])
    assert res.exit_code == 0, res.output
    (ev,) = Store(url).list_evaluations()
    assert (ev.method, ev.run_id, ev.n_trials) == ("vgpa[pretrained]", None, 2)
    assert "vgpa[pretrained]" in res.output  # the printed title too (not eaten as markup)
    gif = tmp_path / "p.gif"
    res = runner.invoke(app, ["render", "--pretrained", "--scenario",
                              str(suite / f"{scene.id}.json"), "--out", str(gif)])
    assert res.exit_code == 0, res.output
    assert gif.read_bytes()[:6] == b"GIF89a"
    res = runner.invoke(app, ["eval", "--pretrained", "--baseline", "direct", "--db", url])
    assert res.exit_code == 2 and "exactly one of" in res.output


def test_the_shipped_policy_exports(tmp_path):
    """`vgpa export --pretrained --out DIR` on the policy this package ships: exit 0, the
    three ONNX files and interface.json, every output within the allclose rule and π^H's
    option under its initiation sets the same as torch's on every checked input."""
    out = tmp_path / "shipped"
    res = CliRunner().invoke(app, ["export", "--pretrained", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert {p.name for p in out.iterdir()} >= {"pi_high.onnx", "pi_push.onnx", "pi_grasp.onnx",
                                               "interface.json"}
    doc = json.loads((out / "interface.json").read_text())
    I.validate_interface(doc)
    ver = doc["verification"]
    assert ver["decision"]["same_option"] == ver["inputs"] == 1000
    assert ver["decision"]["initiation_sets"] == load_pretrained().settings.high.initiation_sets
    assert all(v <= 1 for v in ver["allowance_used"].values())
    assert "the same option on 1000 of 1000" in " ".join(res.output.split())


def test_an_export_that_disagrees_is_one_line(rise, tmp_path, monkeypatch):
    store, record, _ = rise
    real = N.compare

    def off(*a, **k):
        c = real(*a, **k)
        return dataclasses.replace(c, same_option=c.same_option - 3)
    monkeypatch.setattr(N, "compare", off)
    res = CliRunner().invoke(app, ["export", "--run", str(record.id), "--out",
                                   str(tmp_path / "x"), "--db", store.url])
    assert res.exit_code == 2 and "Traceback" not in res.output
    (line,) = res.output.strip().splitlines()
    assert line.startswith(f"error: run {record.id}: the ONNX export disagrees with torch")
    assert "π^H chose another option on 3 of 1000 inputs" in line


def test_the_interface_schema_names_every_exportable_method():
    from vgpa_cli.export.bundle import EXPORTABLE

    schema = json.loads((Path(I.__file__).parents[1] / "data" / "interface.schema.json")
                        .read_text())
    assert set(schema["properties"]["policy"]["properties"]["method"]["enum"]) == set(
        EXPORTABLE)


def test_the_shipped_policy_was_trained_from_a_committed_tree():
    """`--ship` refuses a dirty tree, and the shipped policy was trained from a commit: its
    code version names one, with no .dirty."""
    meta = load_pretrained().meta
    assert "+g" in meta["code_version"] and not meta["code_version"].endswith(".dirty")


def test_the_shipped_policys_test_row_is_its_trials_and_a_rerun_reproduces_them():
    """meta.json states the shipped policy's test row (the held-out suite × 3, camera) with
    every trial's outcome: the row is the aggregate of those trials, they cover the suite as
    it is committed, and re-running a handful (per level the first stored success and the
    first failure) through `vgpa eval --pretrained`'s path gives the same outcomes, step for
    step — what the full `vgpa eval --pretrained --suite scenarios/test --trials 3
    --perception camera` (about 3 minutes) reproduces as a whole."""
    from vgpa_cli.evaluation.perception import make_env
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import suite_hash

    shipped = load_pretrained()
    row = shipped.meta["test_row"]
    assert (row["suite_split"], row["perception"], row["trials_per_scene"], row["shift"]) == (
        "test", "camera", 3, "")
    scenes = {sc.id: sc for sc in load_suite(Path(__file__).resolve().parents[1] / row["suite"])}
    assert suite_hash(list(scenes.values())) == row["suite_hash"]
    outcomes = row["outcomes"]
    assert sorted((o["scenario_id"], o["trial"]) for o in outcomes) == sorted(
        (sid, k) for sid in scenes for k in range(3))
    assert {k: row[k] for k in ("trials", "successes", "success", "success_by_level")} == \
        row_summary(outcomes)
    picks = {}
    for o in outcomes:
        picks.setdefault((o["level"], o["success"]), o)
    env = make_env([scenes[o["scenario_id"]] for o in picks.values()], "camera",
                   row["detector"], world=shipped.world)
    controller = shipped.controller()
    try:
        for o in picks.values():
            r = run_trial(env, controller, scenes[o["scenario_id"]], o["trial"])
            assert (r.success, r.failure_reason, r.steps) == (
                o["success"], o["failure_reason"], o["steps"]), o
    finally:
        env.close()


def test_the_shipped_policy_loads_and_acts():
    """The policy this package ships (vgpa_cli/data/pretrained): it loads, names its run and
    code version, and acts — a finite action in [−1, 1] for a real observation — keeping to
    the options' initiation sets when its run trained with them."""
    from vgpa_cli.export.bundle import EXPORTABLE

    shipped = load_pretrained()
    assert shipped.meta["method"] in EXPORTABLE and shipped.meta["code_version"]
    controller = shipped.controller()
    assert controller.initiation_sets == shipped.settings.high.initiation_sets
    env = StrawberryHarvestEnv([make_scenario([beneath_obstacle()])],
                               world_config=shipped.world)
    obs, _ = env.reset(seed=0)
    controller.begin_trial(env)
    for _ in range(5):
        a = np.asarray(controller.act(env, obs))
        assert a.shape == (5,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)
        obs, *_ = env.step(a)
    env.close()


ROBOT = r'''
import json, sys
import numpy as np

class NoSimulatorHere:
    """A robot's controller: PyBullet, stable-baselines3 and torch are not installed."""
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("pybullet", "pybullet_data", "stable_baselines3", "torch"):
            raise ImportError(f"{name} is not on this robot")
        return None

sys.meta_path.insert(0, NoSimulatorHere())
from vgpa_cli.policy.onnx_runtime import OnnxPolicy

policy = OnnxPolicy(sys.argv[1])
rec = np.load(sys.argv[2])
out = {"choices": [policy.choose(o) for o in rec["observation"]],
       "actions": [[policy.action(j, o).tolist() for j in (0, 1)] for o in rec["observation"]],
       "reached": [[bool(policy.reached(j, o)) for j in (0, 1)] for o in rec["observation"]],
       "loaded": sorted(m.split(".")[0] for m in sys.modules
                        if m.split(".")[0] in ("pybullet", "stable_baselines3", "torch"))}
print(json.dumps(out))
'''


def test_a_robot_runs_the_export_without_simulator_learner_or_torch(rise, exported, tmp_path):
    """`policy/onnx_runtime.py` loads an exported policy in a process where importing
    PyBullet, stable-baselines3 or torch raises, and on observations recorded from a real
    trial its decisions are the in-process export's: the same option, actions equal to
    onnxruntime's in this process to the bit and to torch's within the export check's
    tolerance (`networks.ATOL`, `RTOL`), the same termination tests."""
    import subprocess
    import sys

    from vgpa_cli.policy.onnx_runtime import OnnxPolicy

    _, record, scene = rise
    controller = policy_of_run(record).controller()
    env = StrawberryHarvestEnv([scene], world_config=WorldConfig.from_dict(record.world_config))
    obs, _ = env.reset(seed=trial_seed(scene, 0), options={"scenario": scene})
    rows = []
    baseline = make_baseline("scripted-push")
    baseline.begin_trial(env)
    for _ in range(40):  # a scripted trial's observations: both options' situations
        rows.append(obs["observation"].copy())
        obs, _, term, trunc, _ = env.step(baseline.act(env, obs))
        if term or trunc:
            break
    env.close()
    observations = np.asarray(rows, dtype=np.float32)
    np.savez(tmp_path / "recorded.npz", observation=observations)
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", ROBOT, str(exported.folder),
                           str(tmp_path / "recorded.npz")], capture_output=True, text=True,
                          cwd=tmp_path, env={"PYTHONPATH": str(root), "PATH": "/usr/bin"},
                          timeout=120)
    assert done.returncode == 0, done.stderr
    robot = json.loads(done.stdout.strip().splitlines()[-1])
    assert robot["loaded"] == []
    here = OnnxPolicy(exported.folder)
    for i, o in enumerate(observations):
        assert robot["choices"][i] == here.choose(o)
        for j in (0, 1):
            assert robot["reached"][i][j] == here.reached(j, o)
            assert np.array_equal(np.float32(robot["actions"][i][j]), here.action(j, o))
            goal = np.asarray(here.options[j]["desired_goal"], np.float32)
            with_option = here.with_option(o, j)
            torch_action = controller.actors[j]({
                "observation": (with_option * OBS_SCALE)[None].astype(np.float32),
                "desired_goal": (goal * GOAL_SCALE)[None].astype(np.float32),
                "achieved_goal": (goal * GOAL_SCALE)[None].astype(np.float32)})
            np.testing.assert_allclose(robot["actions"][i][j], np.ravel(torch_action),
                                       atol=N.ATOL, rtol=N.RTOL)
