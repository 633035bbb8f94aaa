"""The env's trials, step for step and bit for bit, as recorded before its speed-up (issue 31).

`tests/data/env_golden.npz` was recorded on commit 67818a4 by `python tests/test_env_golden.py
--record`: committed scenes of `scenarios/test` and `scenarios/train` at every level, driven by
the scripted controllers (direct, scripted push), by a ground-truth "ram" that rises beside
the target (damage, a dropped target), by fixed random action sequences (a timeout, the `auto`
option), from a mid-trial snapshot, under a domain shift, under `push_goal = chain`, with the
`noisy` observer and with the camera and colour detector (one trial calibrating from the cup).

The file keeps each trial's actions and the option switches its controller made before each
step, so the replay here is open loop and needs no controller: it is the env alone that must
give the same numbers back. For every step (and the reset) it keeps 64-bit digests of

- `obs`: observation, achieved and desired goal, the perceived achieved goal;
- `step`: reward, terminated, truncated, `info`, the outcome;
- `world`: the `WorldState` (cup, every fruit, in-cavity flags, time), the trial's contact
  and stem-tension maxima, the commanded cup pose;
- `physics`: PyBullet's own state read directly (cup pose and velocities, every fruit link's
  pose and velocities, every joint's position, velocity and reaction),

digests of the exact bytes (floats by `repr`, which round-trips), plus the rewards, flags and
final maxima in the clear so a failure says where. A speed-up is right only if all of them
come back equal (`np.array_equal`, not allclose) — with one stated exception:

- **Observations that pass through numpy's BLAS** (the camera's back-projection and
  calibration, the `noisy` observer: `BLAS_OBSERVERS`) are compared by value, within
  `OBS_ATOL`, not by their bytes. Which kernel OpenBLAS picks follows the machine
  (`OPENBLAS_CORETYPE`, which some machines of this kind set): with `Haswell` the camera's
  observation under the `all` shift differs in its last bit (5.6e-17 at most) from step 149
  on. That is the rounding of a matrix product, not a change of the env, so the file keeps
  those observations' values (`obs_values`, added by `--values` on the recorded code) and
  the test allows `OBS_ATOL`. Everything the simulator computes itself — the world, the
  physics, the reward, `info` and the outcome — stays bit for bit.
  `test_camera_trials_hold_under_either_blas_kernel` runs the camera trials in a
  subprocess with `OPENBLAS_CORETYPE=Haswell OPENBLAS_L2_SIZE=512` and with neither set.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `python tests/test_env_golden.py --record`
    sys.path.insert(0, str(ROOT))

from vgpa_cli.config import WorldConfig  # noqa: E402
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv  # noqa: E402
from vgpa_cli.envs.observers import make_observer  # noqa: E402
from vgpa_cli.scenarios.io import load_scenario  # noqa: E402
from vgpa_cli.sim.fruit import FRUIT_LINK  # noqa: E402

GOLDEN = Path(__file__).parent / "data" / "env_golden.npz"
KINDS = ("obs", "step", "world", "physics")
BLAS_OBSERVERS = ("camera", "noisy")
"""Observers whose observation passes through numpy's BLAS: compared within `OBS_ATOL`."""
OBS_ATOL = 1e-9
"""Metres (and scaled units) an observation may move by a BLAS kernel's rounding: 1 nm,
seven orders of magnitude above the 5.6e-17 measured and far below any threshold the env
tests (a millimetre)."""

# name, split, scene, controller, observer, world overrides, shift, reset option
TRIALS = [
    ("push-slight", "test", "test-slight-000", "scripted-push", "state", {}, None, None),
    ("push-moderate", "test", "test-moderate-001", "scripted-push", "state", {}, None, None),
    ("push-dense-swallowed", "test", "test-dense-006", "scripted-push", "state", {}, None, None),
    ("push-dense", "test", "test-dense-002", "scripted-push", "state", {}, None, None),
    ("direct-slight", "train", "train-slight-000", "direct", "state", {}, None, None),
    ("direct-moderate", "train", "train-moderate-000", "direct", "state", {}, None, None),
    ("direct-dense-swallowed", "train", "train-dense-004", "direct", "state", {}, None, None),
    ("ram-damage", "test", "test-dense-000", "ram25", "state", {}, None, None),
    ("ram-dropped", "test", "test-moderate-001", "ram15", "state", {}, None, None),
    ("ram-damage-moderate", "test", "test-moderate-013", "ram15", "state", {}, None, None),
    ("random-auto", "train", "train-dense-010", "random", "state", {}, None, "auto"),
    ("random-up", "test", "test-dense-009", "random-up", "state", {}, None, None),
    ("push-shift-all", "test", "test-moderate-006", "scripted-push", "state", {}, "all", None),
    ("push-chain", "train", "train-dense-005", "scripted-push", "state",
     {"task": {"push_goal": "chain"}}, None, None),
    ("push-noisy", "train", "train-moderate-003", "scripted-push", "noisy", {}, None, None),
    ("camera-push", "test", "test-moderate-001", "scripted-push", "camera", {}, None, None),
    ("camera-direct-cup", "train", "train-dense-004", "direct", "camera",
     {"perception": {"calibrate": "cup"}}, None, None),
    ("camera-push-shift", "test", "test-dense-002", "scripted-push", "camera", {}, "all", None),
]
SNAPSHOT = ("push-dense", 40)
"""A trial restarted from `push-dense`'s world after 40 steps, its remaining actions replayed."""


# ---------------------------------------------------------------------- digests
def _digest(parts) -> np.uint64:
    """Arrays by dtype and bytes, anything else by `repr`; a NumPy scalar by its value (an
    `in_cavity` flag is the same flag as `np.bool_` or as `bool`)."""
    h = hashlib.blake2b(digest_size=8)
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(p.dtype.str.encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(repr(p.item() if isinstance(p, np.generic) else p).encode())
        h.update(b"|")
    return np.frombuffer(h.digest(), dtype=np.uint64)[0]


def _obs_parts(env, obs):
    return [obs["observation"], obs["achieved_goal"], obs["desired_goal"],
            np.asarray(env.perceived_achieved())]


def _step_parts(env, reward, terminated, truncated, info):
    o = env.outcome
    return [reward, terminated, truncated, sorted(info.items()),
            (o.done, o.success, o.reason, o.captured)]


def _world_parts(env):
    s, w = env.world_state, env.world
    out = [s.ee, s.ee_velocity, s.axis, s.roll, s.pitch, s.tilt, s.sim_time, s.step]
    for f in s.fruits:
        out += [f.position, f.velocity, f.rest, f.radius, f.is_target, f.in_cavity]
    m = w.monitor
    g = w.gripper
    out += [sorted(m.max_contact.items()), sorted(m.max_tension.items()), m.nan,
            g.target_position, g.target_roll, g.target_pitch, w.step_count]
    return out


def _physics_parts(env):
    w = env.world
    c = w.client
    out = [c.getBasePositionAndOrientation(w.gripper.uid), c.getBaseVelocity(w.gripper.uid)]
    for f in w.fruits:
        out.append(c.getLinkState(f.uid, FRUIT_LINK, computeLinkVelocity=1))
        out.append(c.getJointStates(f.uid, list(range(c.getNumJoints(f.uid)))))
    return out


def _obs_values(env, obs) -> np.ndarray:
    """The observation's numbers themselves, for the observers compared within `OBS_ATOL`."""
    return np.concatenate([np.asarray(p, dtype=np.float64).ravel()
                           for p in _obs_parts(env, obs)])


def _digests(env, obs, step=None) -> list[np.uint64]:
    step_parts = ["reset", sorted(env._info().items())] if step is None else _step_parts(
        env, *step)
    return [_digest(_obs_parts(env, obs)), _digest(step_parts), _digest(_world_parts(env)),
            _digest(_physics_parts(env))]


def _maxima(env) -> np.ndarray:
    m = env.world.monitor
    return np.array([max(m.max_contact.values(), default=0.0),
                     max(m.max_tension.values(), default=0.0), float(m.nan)])


# ---------------------------------------------------------------------- trials
def _env(observer: str, world: dict, shift, scene):
    return StrawberryHarvestEnv(scenarios=[scene], world_config=WorldConfig.from_dict(world),
                                observer=make_observer(observer), shift=shift)


def _trial_seed(scene, trial: int = 0) -> int:
    """`evaluation.protocol.trial_seed`, written out so the file needs no evaluation code."""
    return int(np.random.SeedSequence([int(scene.seed), int(trial)]).generate_state(1)[0])


class _Replay:
    """Drive `env` from recorded actions and option switches, recording what it gives back."""

    def __init__(self, env, obs) -> None:
        self.env, self.obs = env, obs
        self.digests = [_digests(env, obs)]
        self.values = [_obs_values(env, obs)]
        self.rewards: list[float] = []
        self.flags: list[tuple[bool, bool]] = []
        self.reason = None

    def step(self, action) -> bool:
        obs, r, te, tr, info = self.env.step(action)
        self.obs = obs
        self.digests.append(_digests(self.env, obs, (r, te, tr, info)))
        self.values.append(_obs_values(self.env, obs))
        self.rewards.append(r)
        self.flags.append((te, tr))
        self.reason = info["failure_reason"] or ("success" if info["harvest_success"] else None)
        return te or tr

    def result(self) -> dict[str, np.ndarray]:
        return {"digests": np.array(self.digests, dtype=np.uint64),
                "obs_values": np.array(self.values),
                "rewards": np.array(self.rewards, dtype=float),
                "flags": np.array(self.flags, dtype=bool).reshape(-1, 2),
                "maxima": _maxima(self.env), "reason": np.array(str(self.reason)),
                "final": np.concatenate([self.env.world_state.ee] + [
                    f.position for f in self.env.world_state.fruits])}


def replay(spec, actions: np.ndarray, switches: np.ndarray, snapshot_at: int | None = None):
    """Replay one recorded trial open loop; with `snapshot_at`, also the snapshot trial."""
    name, split, sid, _, observer, world, shift, option = spec
    scene = load_scenario(ROOT / "scenarios" / split / f"{sid}.json")
    env = _env(observer, world, shift, scene)
    try:
        obs, _ = env.reset(seed=_trial_seed(scene), options={"scenario": scene, "option": option}
                           if option else {"scenario": scene})
        run = _Replay(env, obs)
        snap = None
        for k, a in enumerate(actions):
            for step, opt in switches:
                if step == k:
                    env.set_option(int(opt))
            if k == snapshot_at:
                snap = env.snapshot()
            if run.step(a):
                assert k == len(actions) - 1, f"{name}: ended early at step {k}"
        out = {name: run.result()}
        if snap is not None:
            obs, _ = env.reset(seed=_trial_seed(scene, 1), options={"snapshot": snap})
            again = _Replay(env, obs)
            for a in actions[snapshot_at:]:
                if again.step(a):
                    break
            out[f"{name}@{snapshot_at}"] = again.result()
        return out
    finally:
        env.close()


# ---------------------------------------------------------------------- recording
def _ram(offset_x: float):
    """Rise beside the true target, `offset_x` off its axis: the rim catches the fruit and
    presses it into the gutter (damage) or tears it off (a dropped target)."""

    def act(env, obs) -> np.ndarray:
        s = env.world_state
        t, e = s.target.position, s.ee
        a = np.zeros(5)
        a[:2] = np.clip((t[:2] + np.array([offset_x, 0.0]) - e[:2]) / 0.01, -1.0, 1.0)
        if not (np.linalg.norm(t[:2] + np.array([offset_x, 0.0]) - e[:2]) > 0.002
                and e[2] < t[2] - 0.06):
            a[2] = 1.0
        return a

    return act


def _random(seed: int, up: bool):
    rng = np.random.default_rng(seed)

    def act(env, obs) -> np.ndarray:
        a = rng.uniform(-1.0, 1.0, 5)
        if up:
            a[2] = abs(a[2])
        return a

    return act


def _controller(kind: str):
    """(begin_trial, act) for a recorded controller; the scripted ones are imported only here,
    when recording."""
    if kind in ("direct", "scripted-push"):
        from vgpa_cli.teachers.baselines import make_baseline

        c = make_baseline(kind)
        return c.begin_trial, c.act
    if kind.startswith("ram"):
        return (lambda env: None), _ram(int(kind[3:]) / 1000.0)
    return (lambda env: None), _random(7 if kind == "random" else 1, up=kind == "random-up")


def record_trial(spec):
    """Run one trial closed loop with its controller: its actions, its option switches and
    what the env gave back (to check that the open-loop replay is the same trial)."""
    name, split, sid, kind, observer, world, shift, option = spec
    scene = load_scenario(ROOT / "scenarios" / split / f"{sid}.json")
    env = _env(observer, world, shift, scene)
    begin, act = _controller(kind)
    switches: list[tuple[int, int]] = []
    try:
        obs, _ = env.reset(seed=_trial_seed(scene), options={"scenario": scene, "option": option}
                           if option else {"scenario": scene})
        begin(env)
        run = _Replay(env, obs)
        actions = []
        while True:
            k = len(actions)
            real = env.set_option
            env.set_option = lambda o, _k=k, _real=real: (switches.append((_k, int(o))),
                                                          _real(o))[1]
            try:
                a = np.asarray(act(env, obs), dtype=float).copy()
            finally:
                del env.set_option
            actions.append(a)
            if run.step(a):
                break
            obs = run.obs
    finally:
        env.close()
    return np.array(actions), np.array(switches, dtype=np.int64).reshape(-1, 2), run.result()


def record(path: Path = GOLDEN) -> dict[str, np.ndarray]:
    data: dict[str, np.ndarray] = {"trials": np.array(json.dumps(TRIALS))}
    for spec in TRIALS:
        actions, switches, closed = record_trial(spec)
        at = SNAPSHOT[1] if spec[0] == SNAPSHOT[0] else None
        replayed = replay(spec, actions, switches, at)
        assert np.array_equal(replayed[spec[0]]["digests"], closed["digests"]), spec[0]
        for name, res in replayed.items():
            for k, v in res.items():
                if k != "obs_values" or spec[4] in BLAS_OBSERVERS:
                    data[f"{name}/{k}"] = v
            print(f"{name:28s} {len(res['rewards']):4d} steps  {str(res['reason']):18s} "
                  f"max contact {res['maxima'][0]:6.2f} N  tension {res['maxima'][1]:6.2f} N")
        data[f"{spec[0]}/actions"] = actions
        data[f"{spec[0]}/switches"] = switches
    np.savez_compressed(path, **data)
    return data


def add_values(path: Path = GOLDEN) -> None:
    """Add `obs_values` of the BLAS observers' trials to the recorded file, replayed on the
    code the file was recorded on (run with `OPENBLAS_CORETYPE` unset, as it was), after
    checking that every digest still comes back: the file stays the recording it was."""
    data = dict(np.load(path))
    for spec in TRIALS:
        if spec[4] not in BLAS_OBSERVERS:
            continue
        name = spec[0]
        at = SNAPSHOT[1] if name == SNAPSHOT[0] else None
        for trial, res in replay(spec, data[f"{name}/actions"], data[f"{name}/switches"],
                                 at).items():
            assert np.array_equal(res["digests"], data[f"{trial}/digests"]), trial
            data[f"{trial}/obs_values"] = res["obs_values"]
            print(f"{trial:28s} {len(res['obs_values']):4d} observations kept by value")
    np.savez_compressed(path, **data)


# ---------------------------------------------------------------------- the test
@pytest.fixture(scope="module")
def gold():
    return dict(np.load(GOLDEN))


def _first_difference(got: np.ndarray, want: np.ndarray) -> str:
    if got.shape != want.shape:
        return f"{got.shape[0] - 1} steps, recorded {want.shape[0] - 1}"
    rows = np.nonzero((got != want).any(axis=1))[0]
    k = int(rows[0])
    return f"step {k}: " + ", ".join(KINDS[j] for j in np.nonzero(got[k] != want[k])[0])


@pytest.mark.parametrize("spec", TRIALS, ids=[t[0] for t in TRIALS])
def test_trial_replays_bit_for_bit(spec, gold):
    name = spec[0]
    at = SNAPSHOT[1] if name == SNAPSHOT[0] else None
    got = replay(spec, gold[f"{name}/actions"], gold[f"{name}/switches"], at)
    for trial, res in got.items():
        want = {k: gold[f"{trial}/{k}"] for k in res if f"{trial}/{k}" in gold}
        exact = slice(0, None)
        if spec[4] in BLAS_OBSERVERS:  # the observation by value, the rest bit for bit
            exact = slice(1, None)
            assert res["obs_values"].shape == want["obs_values"].shape, f"{trial}: steps"
            off = np.abs(res["obs_values"] - want["obs_values"])
            assert off.max() <= OBS_ATOL, (
                f"{trial}: step {int(np.nonzero(off.max(axis=1) > OBS_ATOL)[0][0])}: obs "
                f"off by {off.max():.3g} (> {OBS_ATOL})")
        got_d, want_d = res["digests"][:, exact], want["digests"][:, exact]
        assert np.array_equal(got_d, want_d), (
            f"{trial}: {_first_difference(res['digests'], want['digests'])}")
        for k in ("rewards", "flags", "maxima", "final", "reason"):
            assert np.array_equal(res[k], want[k]), f"{trial}: {k}"


def test_blas_observers_keep_their_values(gold):
    """Every trial compared within a tolerance has its observations' values in the file, and
    those values are the ones the recorded digests were taken of (no other trial is loose)."""
    loose = [t[0] for t in TRIALS if t[4] in BLAS_OBSERVERS]
    assert {"camera-push", "camera-direct-cup", "camera-push-shift", "push-noisy"} <= set(loose)
    for name in loose:
        values = gold[f"{name}/obs_values"]
        assert len(values) == len(gold[f"{name}/digests"])
    assert not [k for k in gold if k.endswith("/obs_values")
                and k.split("/")[0].split("@")[0] not in loose]


BLAS_KERNELS = {"Haswell": {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"},
                "unset": {}}


@pytest.mark.parametrize("kernel", BLAS_KERNELS)
def test_camera_trials_hold_under_either_blas_kernel(kernel):
    """The camera trials replay in a fresh process whichever kernel OpenBLAS picks: with
    `OPENBLAS_CORETYPE=Haswell OPENBLAS_L2_SIZE=512` (set on some machines of this kind) and
    with neither set. The variables are read when numpy loads, hence the subprocess; this
    process's own environment is left as it is."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENBLAS_")}
    env |= BLAS_KERNELS[kernel]
    cameras = [t[0] for t in TRIALS if t[4] == "camera"]
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(Path(__file__)),
         "-k", "test_trial_replays_bit_for_bit and (" + " or ".join(cameras) + ")"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert f"{len(cameras)} passed" in run.stdout


def test_the_recorded_trials_cover_every_way_a_trial_ends(gold):
    """The file exercises what the monitor and the judge decide: a clean harvest, a swallowed
    obstacle, damage (a contact above 10 N), a dropped target (a stem pulled past 6 N), a
    timeout; scripted pushes that switched options."""
    specs = json.loads(str(gold["trials"]))
    assert [tuple(s[:4]) for s in specs] == [tuple(t[:4]) for t in TRIALS]
    names = [t[0] for t in TRIALS] + [f"{SNAPSHOT[0]}@{SNAPSHOT[1]}"]
    reasons = {str(gold[f"{n}/reason"]) for n in names}
    assert {"success", "swallowed_obstacle", "damage", "dropped_target", "timeout"} <= reasons
    for n in names:
        flags = gold[f"{n}/flags"]
        assert len(gold[f"{n}/rewards"]) == len(flags) == len(gold[f"{n}/digests"]) - 1
        assert flags[-1].any() and not flags[:-1].any()
    assert gold["ram-damage/maxima"][0] > 10.0 and gold["ram-dropped/maxima"][1] > 6.0
    assert all(gold[f"{t[0]}/switches"].size for t in TRIALS if t[3] == "scripted-push")


if __name__ == "__main__":
    if "--values" in sys.argv:
        add_values()
    elif "--record" in sys.argv:
        record()
    else:
        sys.exit("usage: python tests/test_env_golden.py --record | --values   (only on the "
                 "code to keep)")
