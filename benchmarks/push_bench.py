"""The push bench (issues 20, 25): π_push alone, the scripted swallow after it, minutes per arm.

Trains the push by one arm (`vgpa_cli.methods.imitation.push_arms`) on the training suite for a fixed
wall-clock budget, under the vision-guided schedule, then evaluates it with the tuned
scripted swallow replanned at every step after its pushes, on the validation split (where
every choice is made: `--suite`, default `scenarios/val`) and on the held-out suite for the
reported row (`--report-suite`, default `scenarios/test`), × trials, state perception unless
said. Reports per level: pushes reaching their sub-goal (true and perceived), hand-overs
inside the grasp's initiation set, harvest, training trials and wall time.

Reference rows need no training: `expert` (the reactive tuned push the imitation arms learn
from), `teacher` (the privileged teacher: per trial, the push family's first member that
harvests in a rollout of the trial's world — it bounds a student of it; privileged, never a
robot's method) and `none` (no push: the swallow from the scenario's start).

A fine-tuning arm (`ibrl`, `rlpd`, `residual`, `ibrl-rlpd`) starts from a saved imitation
arm of the same seed (`--start NAME`, e.g. `dagger-chain-privileged`) and is scored beside
that start: both are evaluated on both suites.

    python benchmarks/push_bench.py --arm dagger --teacher privileged --seeds 0,1 --minutes 11 \\
        --tag privileged --config '{"low_net": [256, 256, 256]}'
    python benchmarks/push_bench.py --arm ibrl --start dagger-chain-privileged --seeds 0,1 \\
        --minutes 15
    python benchmarks/push_bench.py --arm teacher --seeds 0
    python benchmarks/push_bench.py --table          # reports/push_bench.md from every result

Each (arm, push goal, tag, seed) writes `reports/push_bench/ARM-GOAL[-TAG]-sSEED.json`, and a
trained arm its actor (`.pt`) and, for DAgger, its labels (`.labels.npz`); one arm at a time
per core (two at once halve each other's speed — the wall times and `load` say so).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch as th

import vgpa_cli  # noqa: F401
from vgpa_cli.teachers.experts import PushExpert
from vgpa_cli.teachers.privileged import PrivilegedTeacher
from vgpa_cli.config import WorldConfig
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import make_observer
from vgpa_cli.evaluation.push_bench import evaluate_push, summarise
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS
from vgpa_cli.training.config import preset_config, resolve_world
from vgpa_cli.methods.imitation.dagger import load_labels
from vgpa_cli.teachers.bench_trial import actor_policy
from vgpa_cli.methods.imitation.bc import actor_fn
from vgpa_cli.methods.imitation.push_arms import (
    ANCHOR, ARMS, FINE_TUNE, Bench, start_policy, train_arm,
)

OUT = Path("reports/push_bench")
REFERENCE = ("expert", "teacher", "none")


def _acting(ex):
    return lambda obs: ex(obs["observation"])


def evaluate(policy, world: WorldConfig, suite: str, trials: int, perception: str,
             per_trial=None) -> dict:
    """`policy` None (and no `per_trial`): no push at all (the swallow from the start)."""
    scenes = load_suite(suite)
    env = StrawberryHarvestEnv(scenarios=scenes, world_config=world,
                               observer=make_observer(perception))
    t0 = time.perf_counter()
    pushing = policy is not None or per_trial is not None
    records = evaluate_push(env, scenes, trials,
                            policy or (lambda obs: np.zeros(5, np.float32)),
                            per_trial=per_trial, max_pushes=3 if pushing else 0)
    env.close()
    return {"summary": summarise(records), "eval_s": time.perf_counter() - t0,
            "suite": suite, "eval_trials": trials, "perception": perception}


def both(policy, world, args, per_trial=None) -> dict:
    """The choice suite's scores (`summary`, `suite`) and the reported suite's (`report`)."""
    out = evaluate(policy, world, args.suite, args.trials, args.perception, per_trial)
    if args.report_suite:
        out["report"] = evaluate(policy, world, args.report_suite, args.trials,
                                 args.perception, per_trial)
    return out


def run_one(arm: str, seed: int, args) -> dict:
    goal = args.push_goal
    overrides = json.loads(args.config)
    if args.teacher != "scripted":
        overrides["teacher"] = args.teacher
    world = resolve_world({"task": {"push_goal": goal}})
    cfg = preset_config("default", seed=seed, **overrides)
    th.set_num_threads(cfg.torch_threads)
    name = f"{arm}-{goal}{('-' + args.tag) if args.tag else ''}-s{seed}"
    print(f"== {name}: {args.minutes:g} min", flush=True)
    info: dict = {"arm": arm, "train_s": 0.0, "trials": 0}
    per_trial = policy = start = None
    if arm == "expert":
        policy = _acting(PushExpert(world))
    elif arm == "teacher":
        teacher = PrivilegedTeacher(world)
        per_trial = lambda env, s, sd: _acting(teacher.choose(env, s, sd))  # noqa: E731
    elif arm != "none":
        bench = Bench.make(cfg, world)
        if arm in FINE_TUNE:
            bench.start = load_start(args.start, seed)
            bench.anchor = args.anchor
            start = start_policy(bench)
        policy, model, info = train_arm(arm, bench, args.minutes * 60)
        save_arm(name, model, bench, cfg)
        bench.env.close()
    result = {**info, "push_goal": goal, "seed": seed, "minutes": args.minutes,
              "anchor": args.anchor if arm in FINE_TUNE else None,
              "config": overrides, "tag": args.tag, "start_from": args.start if start else "",
              "load": os.getloadavg()[0]}
    result.update(both(policy, world, args, per_trial))
    if start is not None:
        result["start"] = both(start, world, args)
    if arm in FINE_TUNE and FINE_TUNE[arm].get("ibrl"):  # what would ship: the RL actor
        result["actor"] = both(actor_policy(actor_fn(model)), world, args)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    show(result)
    return result


def evaluate_saved(name: str, args) -> None:
    """Score a saved IBRL arm's RL actor alone (without the critic's choice) into its
    result file (`actor`), as a run of the arm now does."""
    path = OUT / f"{name}.json"
    result = json.loads(path.read_text())
    world = resolve_world({"task": {"push_goal": result["push_goal"]}})
    cfg = preset_config("default", seed=result["seed"], **result["config"])
    bench = Bench.make(cfg, world, log=lambda *_: None)
    bench.start = {"actor": th.load(OUT / f"{name}.pt", weights_only=False)["actor"]}
    result["actor"] = both(start_policy(bench), world, args)
    bench.env.close()
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"   {name} RL actor alone: {_cells(result['actor']['summary'])}", flush=True)


def save_arm(name: str, model, bench: Bench, cfg) -> None:
    """The trained actor (a fine-tuning start for other arms) and DAgger's labels."""
    if not hasattr(model, "actor") or arm_of(name) == "tqc":
        return
    OUT.mkdir(parents=True, exist_ok=True)
    th.save({"actor": model.actor.state_dict(), "config": cfg.to_dict()}, OUT / f"{name}.pt")
    if bench.labels is not None and len(bench.labels):
        np.savez_compressed(OUT / f"{name}.labels.npz", **bench.labels.arrays())


def arm_of(name: str) -> str:
    return next(a for a in sorted(ARMS, key=len, reverse=True) if name.startswith(a + "-"))


def load_start(start: str, seed: int) -> dict:
    """A saved imitation arm of this seed: its actor's weights and its labels."""
    if not start:
        raise SystemExit("error: a fine-tuning arm needs --start NAME (a saved imitation arm)")
    base = OUT / f"{start}-s{seed}"
    for suffix in (".pt", ".labels.npz"):
        if not base.with_name(base.name + suffix).is_file():
            raise SystemExit(f"error: no saved start {base}{suffix} (train it first)")
    saved = th.load(base.with_name(base.name + ".pt"), weights_only=False)
    return {"actor": saved["actor"], "labels": load_labels(base.with_name(base.name
                                                                           + ".labels.npz"))}


def _cells(s: dict) -> str:
    return " | ".join(f"{lvl} {100 * s[lvl]['harvest']:.1f}" for lvl in (*LEVELS, "all")
                      if lvl in s)


def show(r: dict) -> None:
    s = r["summary"]
    a = s["all"]
    print(f"   {r['suite']}: {_cells(s)} | pushes {a['pushes']}, reached "
          f"{a['reached_true']:.3f} (perceived {a['reached_perceived']:.3f}), hand-overs in set "
          f"{a['handover_in_set']:.3f} of {a['handovers']}; trained {r.get('train_s', 0):.0f} s, "
          f"{r.get('trials', 0)} trials, load {r.get('load', 0):.1f}", flush=True)
    if "report" in r:
        print(f"   {r['report']['suite']}: {_cells(r['report']['summary'])}", flush=True)
    if "start" in r:
        print(f"   start ({r['start_from']}): {r['start']['suite']} "
              f"{_cells(r['start']['summary'])}", flush=True)
    if "actor" in r:
        print(f"   RL actor alone: {r['actor']['suite']} {_cells(r['actor']['summary'])}",
              flush=True)


def table() -> None:
    groups: dict[tuple, list[dict]] = {}
    for f in sorted(OUT.glob("*.json")):
        r = json.loads(f.read_text())
        if "report" not in r:  # issue 20's results (judged on the test suite): not comparable
            continue
        groups.setdefault((r["arm"], r["push_goal"], r.get("tag", "")), []).append(r)
        if "actor" in r:  # an IBRL arm's RL actor alone (what the pipeline ships)
            groups.setdefault((r["arm"], r["push_goal"], (r.get("tag", "") + " actor").strip()),
                              []).append({**r, **r["actor"], "report": r["actor"]["report"]})

    def mean(rs, part, level, key="harvest"):
        v = [(r[part] if part == "summary" else r[part]["summary"])[level][key] for r in rs]
        return float(np.nanmean(v)) if v else float("nan")

    def each(rs, part, level):
        return "/".join(f"{100 * (r[part] if part == 'summary' else r[part]['summary'])[level]['harvest']:.0f}"
                        for r in rs)

    def levels(rs, part):
        return " / ".join(f"{100 * mean(rs, part, lvl):.1f}" for lvl in LEVELS) + \
            f" / **{100 * mean(rs, part, 'all'):.1f}**"

    lines = ["# Push bench (issue 25)", "",
             "π_push alone, trained on the training suite for the budget; evaluated with the "
             "scripted swallow after it on the validation split (where arms are chosen) and "
             "on the held-out suite (the reported row), × 3 trials, state perception. Mean "
             "over seeds (each seed in brackets). A fine-tuning arm's start is the saved "
             "imitation arm of the same seed, scored in the same run.", "",
             "| arm | sub-goal | seeds | val slight / moderate / dense / **all** | "
             "test slight / moderate / dense / **all** | test in-set | start → tuned, dense "
             "(val; test) | train min | load |",
             "|---|---|---:|---|---|---:|---|---:|---:|"]
    order = {a: i for i, a in enumerate((*REFERENCE, *ARMS))}
    for (arm, goal, tag), rs in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 99),
                                                                      kv[0][2])):
        ft = "–"
        if all("start" in r for r in rs):
            ft = (f"{100 * mean(rs, 'start', 'dense'):.1f} → {100 * mean(rs, 'summary', 'dense'):.1f}"
                  f" ({each(rs, 'start', 'dense')} → {each(rs, 'summary', 'dense')}); "
                  f"{100 * np.mean([r['start']['report']['summary']['dense']['harvest'] for r in rs]):.1f}"
                  f" → {100 * mean(rs, 'report', 'dense'):.1f}")
        lines.append(
            f"| {arm}{(' ' + tag) if tag else ''} | {goal} | {len(rs)} | {levels(rs, 'summary')} "
            f"({each(rs, 'summary', 'all')}) | {levels(rs, 'report')} ({each(rs, 'report', 'all')}) | "
            f"{100 * mean(rs, 'report', 'all', 'handover_in_set'):.1f} | {ft} | "
            f"{np.mean([r.get('train_s', 0) for r in rs]) / 60:.1f} | "
            f"{np.mean([r.get('load', r.get('pid_load', 0)) for r in rs]):.1f} |")
    Path("reports").mkdir(exist_ok=True)
    Path("reports/push_bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", choices=(*ARMS, *REFERENCE))
    ap.add_argument("--push-goal", default="chain", choices=("band", "chain"))
    ap.add_argument("--teacher", default="scripted", choices=("scripted", "privileged"),
                    help="DAgger's push expert (TrainConfig.teacher)")
    ap.add_argument("--start", default="", help="a fine-tuning arm's saved imitation start: "
                    "the result name without -sSEED (e.g. dagger-chain-privileged)")
    ap.add_argument("--anchor", type=float, default=ANCHOR,
                    help="a fine-tuning arm's TD3+BC weight on its start (0: none)")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--minutes", type=float, default=12.0)
    ap.add_argument("--config", default="{}", help="TrainConfig overrides as JSON")
    ap.add_argument("--tag", default="", help="a name for this variant in the table")
    ap.add_argument("--suite", default="scenarios/val",
                    help="where arms are judged and chosen: the validation split")
    ap.add_argument("--report-suite", default="scenarios/test",
                    help="the reported row's suite (read for the report only; '' for none)")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--perception", default="state")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--evaluate-saved", default="", metavar="NAME",
                    help="score a saved IBRL arm's RL actor alone (e.g. ibrl-chain-s0)")
    args = ap.parse_args()
    if args.table:
        table()
        return
    if args.evaluate_saved:
        evaluate_saved(args.evaluate_saved, args)
        return
    if not args.arm:
        ap.error("--arm is required (or --table)")
    for seed in (int(s) for s in args.seeds.split(",")):
        run_one(args.arm, seed, args)


if __name__ == "__main__":
    main()
