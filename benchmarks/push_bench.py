"""The push bench (issue 20): π_push alone, the scripted swallow after it, minutes per arm.

Trains the push by one arm (`vgpa_cli.training.push_arms`) on the training suite for a fixed
wall-clock budget, under the vision-guided schedule, then evaluates it on the held-out suite
(× trials, state perception unless said) with the tuned scripted swallow replanned at every
step after its pushes. Reports per level: pushes reaching their sub-goal (true and
perceived), hand-overs inside the grasp's initiation set, harvest, training trials and wall
time. Two reference rows need no training: `expert` (the reactive scripted push the
imitation arms learn from) and `none` (no push: the swallow from the scenario's start).

    python benchmarks/push_bench.py --arm dagger --push-goal chain --seeds 0,1 --minutes 12
    python benchmarks/push_bench.py --arm ddpg --push-goal band --seeds 0 --minutes 12
    python benchmarks/push_bench.py --table          # reports/push_bench.md from every result

Each (arm, push goal, seed) writes `reports/push_bench/ARM-GOAL[-TAG]-sSEED.json`; one arm at a
time per core (two at once halve each other's speed — the wall times say so).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import vgpa_cli  # noqa: F401
from vgpa_cli.agents.experts import PushExpert
from vgpa_cli.config import WorldConfig
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import make_observer
from vgpa_cli.evaluation.push_bench import evaluate_push, summarise
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS
from vgpa_cli.training.config import preset_config, resolve_world
from vgpa_cli.training.push_arms import ARMS, Bench, train_arm

OUT = Path("reports/push_bench")


def evaluate(policy, world: WorldConfig, suite: str, trials: int, perception: str) -> dict:
    """`policy` None: no push at all (the swallow from the scenario's start)."""
    scenes = load_suite(suite)
    env = StrawberryHarvestEnv(scenarios=scenes, world_config=world,
                               observer=make_observer(perception))
    t0 = time.perf_counter()
    records = evaluate_push(env, scenes, trials, policy or (lambda obs: np.zeros(5, np.float32)),
                            max_pushes=3 if policy else 0)
    env.close()
    return {"summary": summarise(records), "eval_s": time.perf_counter() - t0,
            "suite": suite, "eval_trials": trials, "perception": perception}


def run_one(arm: str, goal: str, seed: int, minutes: float, overrides: dict, tag: str,
            suite: str, trials: int, perception: str) -> dict:
    world = resolve_world({"task": {"push_goal": goal}})
    cfg = preset_config("default", seed=seed, **overrides)
    print(f"== {arm} / {goal} / seed {seed}: {minutes:g} min", flush=True)
    info: dict = {"arm": arm, "train_s": 0.0, "trials": 0}
    if arm == "expert":
        policy = (lambda ex: (lambda obs: ex(obs["observation"])))(PushExpert(world))
    elif arm == "none":
        policy = None
    else:
        bench = Bench.make(cfg, world)
        policy, _, info = train_arm(arm, bench, minutes * 60)
        bench.env.close()
    result = {**info, "push_goal": goal, "seed": seed, "minutes": minutes, "config": overrides,
              "tag": tag, "pid_load": os.getloadavg()[0]}
    result.update(evaluate(policy, world, suite, trials, perception))
    name = f"{arm}-{goal}{('-' + tag) if tag else ''}-s{seed}.json"
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / name).write_text(json.dumps(result, indent=1) + "\n")
    show(result)
    return result


def show(r: dict) -> None:
    s = r["summary"]
    cells = " | ".join(f"{lvl} {100 * s[lvl]['harvest']:.1f}" for lvl in (*LEVELS, "all")
                       if lvl in s)
    a = s["all"]
    print(f"   harvest: {cells} | pushes {a['pushes']}, reached {a['reached_true']:.3f} "
          f"(perceived {a['reached_perceived']:.3f}), hand-overs in set "
          f"{a['handover_in_set']:.3f} of {a['handovers']}; trained {r.get('train_s', 0):.0f} s, "
          f"{r.get('trials', 0)} trials", flush=True)


def table() -> None:
    rows = []
    for f in sorted(OUT.glob("*.json")):
        r = json.loads(f.read_text())
        rows.append(r)
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["arm"], r["push_goal"], r.get("tag", "")), []).append(r)
    lines = ["# Push bench (issue 20)", "",
             "π_push alone, trained on the training suite for the budget, evaluated on the "
             "held-out suite with the scripted swallow after it; state perception. Mean over "
             "seeds (each seed's value in brackets).", "",
             "| arm | sub-goal | seeds | pushes reaching sub-goal (true / perceived) | "
             "hand-overs in initiation set | harvest slight / moderate / dense / **all** | "
             "weakest level, worst seed | train min | training trials |",
             "|---|---|---:|---|---|---|---:|---:|---:|"]
    for (arm, goal, tag), rs in sorted(groups.items()):
        def m(level, key):
            v = [r["summary"][level][key] for r in rs if level in r["summary"]]
            return float(np.nanmean(v)) if v else float("nan")

        def each(level, key):
            return "/".join(f"{100 * r['summary'][level][key]:.0f}" for r in rs)

        harvest = " / ".join(f"{100 * m(lvl, 'harvest'):.1f}" for lvl in LEVELS[:3])
        lines.append(
            f"| {arm}{(' ' + tag) if tag else ''} | {goal} | {len(rs)} | "
            f"{100 * m('all', 'reached_true'):.1f} / {100 * m('all', 'reached_perceived'):.1f} | "
            f"{100 * m('all', 'handover_in_set'):.1f} ({each('all', 'handover_in_set')}) | "
            f"{harvest} / **{100 * m('all', 'harvest'):.1f}** ({each('all', 'harvest')}) | "
            f"{100 * min(r['summary'][lvl]['harvest'] for r in rs for lvl in LEVELS[:3]):.1f} | "
            f"{np.mean([r.get('train_s', 0) for r in rs]) / 60:.1f} | "
            f"{np.mean([r.get('trials', 0) for r in rs]):.0f} |")
    Path("reports").mkdir(exist_ok=True)
    Path("reports/push_bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", choices=(*ARMS, "expert", "none"))
    ap.add_argument("--push-goal", default="chain", choices=("band", "chain"))
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--minutes", type=float, default=12.0)
    ap.add_argument("--config", default="{}", help="TrainConfig overrides as JSON")
    ap.add_argument("--tag", default="", help="a name for this variant in the table")
    ap.add_argument("--suite", default="scenarios/val",
                    help="where the arm is judged: the validation split (every choice is made "
                    "there); pass scenarios/test only for a reported row")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--perception", default="state")
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    if args.table:
        table()
        return
    if not args.arm:
        ap.error("--arm is required (or --table)")
    seeds = [int(s) for s in args.seeds.split(",")]
    for seed in seeds:
        run_one(args.arm, args.push_goal, seed, args.minutes, json.loads(args.config),
                args.tag, args.suite, args.trials, args.perception)


if __name__ == "__main__":
    main()
