"""Control steps per second of the env against raw `stepSimulation` on the same world.

Both loops run on the same scenarios with the same 10 physics sub-steps per control step, in
one process, each in its own world, taking turns every `--chunk` control steps (which goes
first alternates) so the machine's noise hits both alike. Rates are computed from this
process's CPU time (`time.process_time`), which other work on a shared 2-core machine disturbs
far less than wall time; wall-clock rates are reported beside them. The ratio env / raw is the
cost of everything the env adds: driving the cup, watching contacts and stem loads every
sub-step, judging the outcome, building observations. Goal: ≥ 0.8.

`ratio` is over all the steps; each round's own ratio is printed as a spread (quartiles). The
turns were rounds of 2,000 steps once: on a loaded machine one commit then read 0.60 to 0.78
from run to run, the load changing between an env round and the raw round it was compared with.

    python benchmarks/env_throughput.py [--steps 1000] [--rounds 10] [--chunk 50]
    python benchmarks/env_throughput.py --profile random|push [--steps 4000]

`--profile` runs cProfile instead: `random` on the benchmark's own loop (random actions),
`push` on scripted-push trials of the training scenes, and prints where the time goes — each
function's cumulative and own share of the total. Every PyBullet call is wrapped in a Python
function of its name, so `stepSimulation` (the physics) and each query show as rows of their
own rather than inside their callers (cProfile cannot see a builtin called through the
client's bound partials); the wrappers and the profiler inflate Python's share a little.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import platform
import time
from pathlib import Path

import pstats

import numpy as np

import vgpa_cli  # noqa: F401
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.scenarios.generator import generate_suite


def _clock() -> tuple[float, float]:
    return time.process_time(), time.perf_counter()


def _rates(steps: int, t0: tuple[float, float]) -> tuple[float, float]:
    cpu, wall = _clock()
    return steps / (cpu - t0[0]), steps / (wall - t0[1])


def run_env(env: StrawberryHarvestEnv, steps: int, rng: np.random.Generator):
    env.reset(seed=int(rng.integers(1 << 30)))
    actions = rng.uniform(-1, 1, (steps, 5)).astype(np.float32)
    t0 = _clock()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return _rates(steps, t0)


def _spent(t0: tuple[float, float]) -> np.ndarray:
    cpu, wall = _clock()
    return np.array([cpu - t0[0], wall - t0[1]])


def env_turns(env: StrawberryHarvestEnv, rng: np.random.Generator):
    """`run_env` a turn at a time: `send(n)` runs n more steps and returns their (CPU, wall)
    seconds."""
    env.reset(seed=int(rng.integers(1 << 30)))
    n = yield
    while True:
        actions = rng.uniform(-1, 1, (n, 5)).astype(np.float32)
        t0 = _clock()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        n = yield _spent(t0)


def raw_turns(env: StrawberryHarvestEnv, rng: np.random.Generator):
    """`run_raw` a turn at a time (a reset every 200 steps, as there)."""
    env.reset(seed=int(rng.integers(1 << 30)))
    w = env.world
    c, sub = w.client, w.cfg.physics.substeps
    pos = np.asarray(w.gripper.target_position, dtype=float)
    done = 0
    n = yield
    while True:
        moves = rng.uniform(-1, 1, (n, 3)) * 0.01
        t0 = _clock()
        for m in moves:
            pos = np.clip(pos + m, w._ws_lo, w._ws_hi)
            c.changeConstraint(w.gripper.constraint, pos.tolist(), maxForce=40.0)
            for _ in range(sub):
                c.stepSimulation()
            done += 1
            if done % 200 == 0:
                env.reset()
                pos = np.asarray(w.gripper.target_position, dtype=float)
        n = yield _spent(t0)


def run_raw(env: StrawberryHarvestEnv, steps: int, rng: np.random.Generator):
    """The same world, stepped bare: the cup moved by the same constraint, nothing watched."""
    env.reset(seed=int(rng.integers(1 << 30)))
    w = env.world
    c, n = w.client, w.cfg.physics.substeps
    cid = w.gripper.constraint
    pos = np.asarray(w.gripper.target_position, dtype=float)
    moves = rng.uniform(-1, 1, (steps, 3)) * 0.01
    t0 = _clock()
    for k in range(steps):
        pos = np.clip(pos + moves[k], w._ws_lo, w._ws_hi)
        c.changeConstraint(cid, pos.tolist(), maxForce=40.0)
        for _ in range(n):
            c.stepSimulation()
        if (k + 1) % 200 == 0:
            env.reset()
            pos = np.asarray(w.gripper.target_position, dtype=float)
    return _rates(steps, t0)


def _named(name: str, f):
    """A Python function called `name` that calls `f`: a row of its own in cProfile."""
    def call(*a, **k):
        return f(*a, **k)
    call.__code__ = call.__code__.replace(co_name=name, co_qualname=name)
    return call


def _expose_pybullet(env: StrawberryHarvestEnv) -> None:
    """Wrap every PyBullet function the client has bound so far (all the env uses, after a
    warm-up) so the profile names them."""
    c = env.world.client
    for name, v in list(vars(c).items()):
        if isinstance(v, functools.partial):
            object.__setattr__(c, name, _named(f"pybullet.{name}", v))


def _push_trials(env: StrawberryHarvestEnv, steps: int) -> None:
    """Scripted-push trials on the env's scenes, in order, until `steps` steps have run."""
    from vgpa_cli.teachers.baselines import make_baseline

    done, k = 0, 0
    while done < steps:
        scene = env.scenarios[k % len(env.scenarios)]
        c = make_baseline("scripted-push")
        obs, _ = env.reset(seed=k, options={"scenario": scene})
        c.begin_trial(env)
        while True:
            obs, _, term, trunc, _ = env.step(c.act(env, obs))
            done += 1
            if term or trunc:
                break
        k += 1


def profile(env: StrawberryHarvestEnv, kind: str, steps: int, top: int = 30) -> None:
    rng = np.random.default_rng(0)
    work = (lambda: run_env(env, steps, rng)) if kind == "random" else (
        lambda: _push_trials(env, steps))
    run_env(env, 200, rng)
    _push_trials(env, 50)  # every call the env makes is bound once
    _expose_pybullet(env)
    prof = cProfile.Profile()
    prof.runcall(work)
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, own, cumulative, callers)
    total = max(v[3] for v in stats.values())  # the profiled work itself
    rows = sorted(stats.items(), key=lambda kv: -kv[1][3])
    print(f"cProfile, {kind} actions, {steps} control steps: {total:.2f} s in all "
          f"({total / steps * 1e6:.0f} µs a step under the profiler)")
    print(f"{'cumulative':>10} {'own':>6} {'calls/step':>10}  function")
    for (file, line, name), (_, calls, own, cum, _) in rows[:top]:
        where = name if name.startswith("pybullet.") or file == "~" else (
            f"{Path(file).parent.name}/{Path(file).name}:{line} {name}")
        print(f"{cum / total:9.1%} {own / total:6.1%} {calls / steps:10.2f}  {where}")
    physics = sum(v[2] for (_, _, n), v in stats.items() if n == "pybullet.stepSimulation")
    print(f"stepSimulation: {physics / total:.1%} of the time; everything else "
          f"{1 - physics / total:.1%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=1000, help="steps of each loop per round")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--chunk", type=int, default=50, help="steps per turn")
    ap.add_argument("--out", default="reports/env_throughput.json")
    ap.add_argument("--profile", choices=("random", "push"), default=None)
    args = ap.parse_args()
    scenarios = generate_suite(0, "train", 100)
    env = StrawberryHarvestEnv(scenarios=scenarios)
    if args.profile:
        profile(env, args.profile, args.steps)
        return
    # one seed for both: their first resets pick the same scene, and the later (unseeded)
    # ones follow each env's own stream alike, so both loops step through the same scenes
    turns = {"env": env_turns(env, np.random.default_rng(0)),
             "raw": raw_turns(StrawberryHarvestEnv(scenarios=scenarios),
                              np.random.default_rng(0))}
    for t in turns.values():
        next(t)
        t.send(200)  # warm up
    spent = {k: np.zeros((args.rounds, 2)) for k in turns}
    per_round = max(1, args.steps // args.chunk)
    for r in range(args.rounds):
        for j in range(per_round):
            for k in (("env", "raw") if (r * per_round + j) % 2 == 0 else ("raw", "env")):
                spent[k][r] += turns[k].send(args.chunk)
    steps = per_round * args.chunk
    rate = {k: steps * args.rounds / v.sum(axis=0) for k, v in spent.items()}  # (CPU, wall)
    e, ew = rate["env"]
    r, rw = rate["raw"]
    rounds = spent["raw"][:, 0] / spent["env"][:, 0]
    q25, q50, q75 = np.percentile(rounds, [25, 50, 75]).tolist()
    result = {
        "env_steps_per_s": round(e, 1), "raw_steps_per_s": round(r, 1),
        "ratio": round(e / r, 3), "round_ratio_quartiles": [round(q25, 3), round(q50, 3),
                                                            round(q75, 3)],
        "wall_env_steps_per_s": round(ew, 1),
        "wall_raw_steps_per_s": round(rw, 1), "wall_ratio": round(ew / rw, 3),
        "substeps": env.cfg.physics.substeps,
        "rounds": args.rounds, "steps_per_round": steps, "chunk": args.chunk,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "note": "two worlds taking turns every chunk steps in one run; compare ratios, not "
                "absolute times",
    }
    print(f"env: {e:8.1f} control steps per CPU-second   ({ew:8.1f} per wall second)")
    print(f"raw: {r:8.1f} control steps per CPU-second   ({rw:8.1f} per wall second)"
          f"  (stepSimulation × {env.cfg.physics.substeps})")
    print(f"ratio env/raw: {e / r:.3f} CPU, {ew / rw:.3f} wall  (goal ≥ 0.8); "
          f"rounds {q25:.3f} / {q50:.3f} / {q75:.3f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
