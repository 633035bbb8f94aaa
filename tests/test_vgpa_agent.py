"""The VGPA agent of issue 13: one low-level policy per option, actors that see only
perception, the start-state curriculum kept out of validation and evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import vgpa_cli  # noqa: F401
from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.policy.observation import scale_obs
from vgpa_cli.rl.sb3_adapter import batch
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import CameraObserver
from vgpa_cli.sim.fruit import FRUIT_LINK
from vgpa_cli.methods.vgpa.build import OPTIONS, build_agent
from vgpa_cli.training.config import preset_config
from vgpa_cli.training.contract import EpisodeResult
from vgpa_cli.methods.vgpa.episode import optimise, run_episode

th.set_num_threads(1)


@pytest.fixture(scope="module")
def agent():
    return build_agent(preset_config('smoke', low={"learning_starts": 0}))


def test_with_the_camera_an_unseen_change_of_the_true_world_leaves_the_actors_unchanged(agent):
    """The camera renders once (at the reset) and keeps its estimate; the true world then
    moves (the target's stem swung 8 mm by hand). The true achieved goal changes, the
    perceived observation does not — and neither does any actor's action. The critic, which
    may use the true world, does see it."""
    scene = make_scenario([beneath_obstacle(offset_x=0.004)])
    env = StrawberryHarvestEnv(scenarios=[scene], observer=CameraObserver("color", every=1000))
    obs, _ = env.reset(seed=0, options={"option": "grasp"})
    before = scale_obs(env._obs())
    w = env.world
    target = w.fruits[0]
    for joint in range(w.client.getNumJoints(target.uid)):
        if w.client.getJointInfo(target.uid, joint)[2] == w.client.JOINT_REVOLUTE:
            w.client.resetJointState(target.uid, joint, 0.1)  # ~8 mm on an 8 cm stem
            break
    env.world_state = w.state()
    env._perceive()  # the camera's cached estimate: it does not render again
    after = scale_obs(env._obs())
    moved = np.linalg.norm(env.world_state.target.position - env.world_state.target.rest)
    assert moved > 0.005
    assert np.array_equal(before["observation"], after["observation"])
    assert not np.array_equal(before["achieved_goal"], after["achieved_goal"])
    for option in OPTIONS:
        model = agent.low[option]
        a0, a1 = model.actor_action(batch(before)), model.actor_action(batch(after))
        assert np.array_equal(a0, a1), option
        with th.no_grad():
            x0 = {k: th.as_tensor(v) for k, v in batch(before).items()}
            x1 = {k: th.as_tensor(v) for k, v in batch(after).items()}
            act = th.as_tensor(a0)[None]
            q0, q1 = model.critic(x0, act)[0], model.critic(x1, act)[0]
        assert not th.equal(q0, q1), option
    env.close()


def test_each_option_trains_only_on_its_own_samples(agent):
    rng = np.random.default_rng(0)
    for _ in range(20):  # until both options have acted (vision-guided: a push where needed)
        scene = agent.train_scenes[int(rng.integers(len(agent.train_scenes)))]
        run_episode(agent, scene, True, 0.5, rng)
        if all(m.replay_buffer.pos for m in agent.low.values()):
            break
    for option, model in agent.low.items():
        rb = model.replay_buffer
        n = rb.pos
        assert n > 0
        goals = rb.observations["desired_goal"][:n, 0, :2]
        assert np.all(np.argmax(goals, axis=1) == option), option  # only its own option
    push_before = [p.detach().clone() for p in agent.low[R.PUSH].policy.parameters()]
    grasp_before = [p.detach().clone() for p in agent.low[R.GRASP].policy.parameters()]
    grasp_only = EpisodeResult(agent.train_scenes[0], False, np.zeros(2), 0, None, 40,
                               [{"option": R.GRASP, "source": "policy", "steps": 40,
                                 "achieved": False}])
    optimise(agent, grasp_only)
    assert all(th.equal(a, b) for a, b in zip(push_before,
                                             agent.low[R.PUSH].policy.parameters()))
    assert not all(th.equal(a, b) for a, b in zip(grasp_before,
                                                 agent.low[R.GRASP].policy.parameters()))


def test_curriculum_starts_never_appear_in_validation_or_evaluation(tmp_path, monkeypatch):
    """Every training episode may start from the curriculum (share 1): a recorded world or a
    moved cup. Validation and evaluation reset only to the scenario's own start (its cup
    pose within the env's start jitter), with no recorded world."""
    import vgpa_cli.methods.vgpa.algorithm1 as alg

    monkeypatch.setenv("VGPA_WORKERS", "1")  # the resets are watched in this process
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.protocol import evaluate
    from vgpa_cli.training.methods import controller_for_run
    from vgpa_cli.training.runner import start_run

    phase = {"now": "train"}
    resets: list[tuple[str, bool, float]] = []
    real_reset = StrawberryHarvestEnv.reset

    def reset(self, *, seed=None, options=None):
        out = real_reset(self, seed=seed, options=options)
        o = options or {}
        own = _suite_scene(self, self.scenario.id)  # the scene as its suite has it
        moved = float(np.max(np.abs(np.subtract(self.world.scenario.gripper_start.position,
                                                own.gripper_start.position))))
        resets.append((phase["now"], "snapshot" in o and o["snapshot"] is not None, moved))
        return out

    real_validate = alg.validate

    def validate(agent, twin=None):
        phase["now"] = "validation"
        try:
            return real_validate(agent, twin)
        finally:
            phase["now"] = "train"

    monkeypatch.setattr(StrawberryHarvestEnv, "reset", reset)
    monkeypatch.setattr(alg, "validate", validate)
    store = Store(f"sqlite:///{tmp_path / 'c.db'}")
    cfg = preset_config('smoke', run={"epochs": 2, "episodes_per_epoch": 6}, curriculum={"share": 1.0})
    rid = start_run(cfg, store, tmp_path / "runs")
    jitter = 0.005 + 1e-9
    train = [r for r in resets if r[0] == "train"]
    assert any(snap or moved > jitter for _, snap, moved in train)  # the curriculum ran
    val = [r for r in resets if r[0] == "validation"]
    assert val and all(not snap and moved <= jitter for _, snap, moved in val)
    phase["now"] = "evaluation"
    controller = controller_for_run(store.get_run(rid))
    scenes = [make_scenario([beneath_obstacle(offset_x=0.004)], sid="e0"),
              make_scenario(sid="e1")]
    evaluate(controller, scenes, 1, "state", store, "vgpa", run_id=rid, progress=False)
    ev = [r for r in resets if r[0] == "evaluation"]
    assert len(ev) == 2 and all(not snap and moved <= jitter for _, snap, moved in ev)


# ---------------------------------------------------------------------------- vgpa-demo
def test_demo_actor_loss_against_hand_worked_numbers():
    from vgpa_cli.methods.imitation.demo import AUX_LOSS_WEIGHT, PRM_LOSS_WEIGHT, demo_actor_loss

    rl = th.tensor(4.0)                                   # the RL part (−Q, action penalty)
    pi = th.tensor([[0.5, 0.0], [0.0, 0.0]])              # the policy on two demo states
    a = th.tensor([[0.0, 0.0], [1.0, 1.0]])               # the demonstrated actions
    keep = th.tensor([[1.0], [0.0]])                      # the Q-filter keeps the first only
    got = demo_actor_loss(rl, pi, a, keep)
    assert float(got) == pytest.approx(PRM_LOSS_WEIGHT * 4.0 + AUX_LOSS_WEIGHT * 0.25)


def test_ddpg_update_clips_its_target_to_the_value_range_and_penalises_actions():
    """HER's DDPG recipe: targets clipped to [−1/(1 − γ), 0] (0/−1 rewards), an L2 penalty
    on the actions in the actor's loss. A batch whose every reward is −1 and whose critic
    target says +5 trains the critic towards 0 (the clip), never towards +5 − 1."""
    agent = build_agent(preset_config('smoke', low={"learning_starts": 0}))
    model = agent.low[R.PUSH]
    rng = np.random.default_rng(0)
    for _ in range(2):
        run_episode(agent, agent.train_scenes[0], True, 0.5, rng)
    for p in model.critic_target.parameters():  # a critic target that says +5 everywhere
        th.nn.init.zeros_(p)
    last = list(model.critic_target.parameters())[-1]
    th.nn.init.constant_(last, 5.0)
    from vgpa_cli.rl.fast import unpack

    rows = model.training_batches(1, 16)["packed"]
    cols = model.replay_buffer.columns
    b = unpack(cols, rows)  # views of the rows
    b["rewards"][:] = -1.0
    b["dones"][:] = 0.0
    model.training_batches = lambda n, r: {"packed": np.repeat(rows, n, 0)}  # type: ignore[method-assign]
    model.tau = 0.0  # keep the target as it is
    for _ in range(4):
        model.train(50, 16)
    obs = {k: th.as_tensor(np.ascontiguousarray(v[0])) for k, v in b["obs"].items()}
    after = model.critic(obs, th.as_tensor(np.ascontiguousarray(b["actions"][0])))[0].detach()
    assert float(after.mean()) == pytest.approx(0.0, abs=0.1)  # the clipped target, not 4.9



def test_vgpa_demo_is_its_own_method_and_learns_from_its_options_demonstrations(tmp_path):
    import json

    from vgpa_cli.db.store import Store
    from vgpa_cli.errors import VgpaError
    from vgpa_cli.training.methods import controller_for_run, method_config
    from vgpa_cli.training.runner import start_run

    with pytest.raises(VgpaError, match="vgpa-demo"):  # a vgpa run that learns from demos
        method_config("vgpa", "smoke", start={"demonstrations": {}})
    store = Store(f"sqlite:///{tmp_path / 'd.db'}")
    cfg = method_config('vgpa-demo', 'smoke', run={"epochs": 2})
    rid = start_run(cfg, store, tmp_path / "runs")
    run = store.get_run(rid)
    assert run.method == "vgpa-demo" and run.config["start"]["demonstrations"] is not None
    demos = np.load(f"{run.run_dir}/demos.npz")
    assert set(np.unique(demos["trial_controller"])) == {"oracle", "scripted-push"}
    seen = set().union(*(json.loads(e) for e in store.epochs_frame([rid])["extra"]))
    assert {"bc_kept_push", "bc_kept_grasp"} <= seen  # the Q-filter ran, per option
    assert controller_for_run(run).name == "vgpa-demo"  # evaluation: the policy alone


def test_demo_buffers_hold_only_their_options_harvested_steps(tmp_path):
    from vgpa_cli.methods.imitation.demo import load_demo_buffers
    from vgpa_cli.policy.observation import OBS_LAYOUT
    from vgpa_cli.evaluation.demos import record_demos, write_demos

    from vgpa_cli.scenarios.io import load_suite

    scenes = [s for s in load_suite("scenarios/train")  # trial 0 needs a push (certified)
              if s.certificate["trials"][0]["plan"]["pushes"] > 0][:1]
    env = StrawberryHarvestEnv(scenarios=scenes)
    arrays = record_demos(scenes, ["oracle"], 1, env)
    env.close()
    path = write_demos(arrays, tmp_path / "d.npz", {"suite": "x"})
    buffers = load_demo_buffers(path, OPTIONS, env.compute_reward, scale_obs, OBS_LAYOUT)
    for option, buf in buffers.items():
        assert len(buf) == int((arrays["option"] == option).sum())
        assert np.all(np.argmax(buf.obs["desired_goal"][:, :2], axis=1) == option)
    # the oracle harvested: its last grasp transition reaches the sub-goal (reward 0)
    assert buffers[R.GRASP].rewards[-1] == 0.0


def test_domain_randomised_training_draws_each_trial_from_the_shift(monkeypatch):
    """`randomize = "fruit-size"`: every training trial's world is drawn from the shift (from
    the trial's seed), validation keeps the run's nominal world, and a bad name is one line."""
    from vgpa_cli.errors import ConfigError
    from vgpa_cli.methods.vgpa.episode import validate

    cfg = preset_config('smoke', run={"randomize": 'fruit-size'})
    assert cfg.to_dict()["run"]["randomize"] == "fruit-size"  # the stored config says so
    agent = build_agent(cfg)
    rng = np.random.default_rng(0)
    scene = agent.train_scenes[0]
    radii = set()
    for _ in range(3):
        run_episode(agent, scene, False, 0.5, rng)
        assert agent.env.base.shift_sample is not None
        radii.add(round(agent.env.base.world.fruits[0].radius, 6))
    assert len(radii) == 3 and scene.target.radius not in radii  # a new draw every trial
    seen = []
    real = StrawberryHarvestEnv.reset

    def reset(self, *, seed=None, options=None):
        out = real(self, seed=seed, options=options)
        seen.append((self.shift, round(self.world.fruits[0].radius, 6),
                     _suite_scene(self, self.scenario.id).target.radius))
        return out

    monkeypatch.setattr(StrawberryHarvestEnv, "reset", reset)
    validate(agent)
    assert seen and all(shift is None and r == round(nominal, 6) for shift, r, nominal in seen)
    assert agent.env.base.shift is not None  # back on for training
    with pytest.raises(ConfigError):
        preset_config('smoke', run={"randomize": 'no-such-shift'})


def test_a_randomised_run_is_its_own_row():
    """Evaluations of a run trained under domain randomisation are named for it, so Table I
    and the robustness table never pool it with the method's plain seeds."""
    from types import SimpleNamespace

    from vgpa_cli.training.methods import is_privileged, run_label

    plain = SimpleNamespace(method="vgpa", config={"randomize": ""})
    shifted = SimpleNamespace(method="vgpa", config={"randomize": "all"})
    own = SimpleNamespace(method="vgpa-demo", config={"randomize": "/x/my-shift.toml"})
    assert run_label(plain) == "vgpa" and run_label(shifted) == "vgpa[randomize all]"
    assert run_label(own) == "vgpa-demo[randomize my-shift]"
    assert not is_privileged(run_label(shifted))


def test_episodes_under_initiation_sets_store_what_is_open_at_each_next_state():
    """`initiation_sets`: every DIOL transition carries the options open at s′ (the push only
    where a perceived obstacle is in the grasp's way), and π^H never chose a closed push."""
    from vgpa_cli.policy.observation import HIGH_LEVEL_SLICES, unscale_obs
    from vgpa_cli.policy.observation import OBS_DIM, available_options

    def full(high_obs):  # the high level's slots back in a whole (scaled) observation
        o, k = np.zeros(OBS_DIM, np.float32), 0
        for sl in HIGH_LEVEL_SLICES:
            o[sl] = high_obs[k:k + sl.stop - sl.start]
            k += sl.stop - sl.start
        return unscale_obs(o)

    # one-step rows (the default `high_returns`), stored in order: an option starts after
    # a row that ended one
    agent = build_agent(preset_config('smoke', low={"learning_starts": 0}, high={"initiation_sets": True}))
    scenes = [make_scenario(obstacles=[beneath_obstacle()]), make_scenario()]
    for k in range(4):
        run_episode(agent, scenes[k % 2], vision_guided=False, epsilon=1.0,
                    rng=np.random.default_rng(k))
    b, task = agent.high.buffer, agent.env.base.cfg.task
    n = len(b)
    assert n > 0 and set(np.unique(b.next_avail[:n, 1])) == {1.0}   # the grasp: always open
    for i in range(n):
        np.testing.assert_array_equal(b.next_avail[i], available_options(full(b.next_obs[i]),
                                                                         task))
    starts = [i for i in range(n) if i == 0 or b.ended[i - 1] or b.done[i - 1]]
    assert any(b.option[i] == R.PUSH for i in starts)  # ε = 1 in the obstacle scene pushes
    for i in starts:  # ... and only where the push was open
        if b.option[i] == R.PUSH:
            assert available_options(full(b.obs[i]), task)[0] == 1.0


def _suite_scene(env, sid):
    """A scene as its suite file has it: the env's own (training) scenes, or the validation
    split's, which validation resets to without adding them to the env."""
    if sid in env._by_id:
        return env._by_id[sid]
    from vgpa_cli.scenarios.io import load_suite

    return {s.id: s for s in load_suite("scenarios/val")}[sid]
