"""The push bench (issues 20, 25, 31): π_push alone, the scripted swallow after it.

Trains the push by one arm (`vgpa_cli.methods.imitation.push_arms`) on the training suite,
under the vision-guided schedule, then evaluates it with the tuned scripted swallow replanned
at every step after its pushes on the validation split (`--suite`, default `scenarios/val`:
all 150 scenes × 3 trials, where every choice is made), state perception unless said.

Budgets. `dagger` and the fine-tuning arms (`ibrl`, `rlpd`, `residual`, `ibrl-rlpd`) train on
the pipeline's own trial budget by default (`start.imitation.iterations` ×
`start.imitation.trials`, then `start.finetune.trials`: what `vgpa train --method vgpa-ibrl`
spends), so an arm is the same whatever the machine's load; `--minutes` gives any arm a wall-clock budget instead (the
other arms need it). A fine-tuning arm starts from a saved imitation arm of the same seed
(`--start NAME`, e.g. `dagger-chain-scripted`).

Every evaluation is a record: the val trials of each (arm, seed) go to the database (`--db`,
default `sqlite:///runs/push_bench.db`) as an evaluation with its purpose, so an arm is
compared with its start trial by trial (`--table`: per seed and pooled over seeds, the
paired difference with its interval and McNemar's test; `vgpa compare eval:A eval:B`). The
held-out suite is not read while choosing: a `--suite` holding a held-out scene (by content,
whatever its label) is refused with one line and exit code 2 before anything trains, and so
is any choosing evaluation (`suites.refuse_choice_on_held_out`); `--report NAME` evaluates a
chosen arm's saved actor on `scenarios/test` afterwards, for the reported row only, and
prints nothing of val.

Reference rows need no training: `expert` (the reactive tuned push the imitation arms learn
from), `teacher` (the privileged teacher: per trial, the push family's first member that
harvests in a rollout of the trial's world — privileged, never a robot's method) and `none`
(no push: the swallow from the scenario's start).

    python benchmarks/push_bench.py --arm dagger --tag scripted --seeds 0,1,2
    python benchmarks/push_bench.py --arm dagger --teacher privileged --tag privileged --seeds 0,1,2
    python benchmarks/push_bench.py --arm ibrl --start dagger-chain-scripted --seeds 0,1,2
    python benchmarks/push_bench.py --table          # the record's table, from the record
    python benchmarks/push_bench.py --table --db sqlite:///runs/push_bench.db --json-dir reports/push_bench
    python benchmarks/push_bench.py --report ibrl-chain-s0   # after the choice: test × 3

Each (arm, push goal, tag, seed) writes `reports/push_bench/ARM-GOAL[-TAG]-sSEED.json` (its
summary, training history and evaluation id), its actor (`.pt`) and, for DAgger, its labels
(`.labels.npz`). Trials run in one forked worker per core (`VGPA_WORKERS`); one arm at a time.

The record (issue 37): the JSONs are copied to `results/push_bench/` and their evaluations
into `results/vgpa-results.db` (`vgpa results add`), with each JSON's `evaluation_id` the
record's. `--table` reads a folder of JSONs (`--json-dir`, default the record's) and the
trials from `--db` (default, with `--table`, the record), finds each result's evaluation by
its method (`push-bench:NAME`) and purpose (`choose push arm: NAME`), and refuses a JSON
whose `evaluation_id` is not that evaluation's id there; it writes `table.md` beside the
JSONs and `reports/push_bench.md`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

import vgpa_cli  # noqa: F401
from vgpa_cli.config import WorldConfig
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import make_observer
from vgpa_cli.evaluation.compare import compare_trials
from vgpa_cli.evaluation.push_bench import evaluate_push, store_push_evaluation, summarise
from vgpa_cli.methods.imitation.bc import actor_fn
from vgpa_cli.methods.imitation.dagger import load_labels
from vgpa_cli.methods.imitation.bench import ANCHOR, Bench
from vgpa_cli.methods.imitation.push_arms import (
    ARMS, FINE_TUNE, PIPELINE_BUDGET, start_policy, train_arm,
)
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS
from vgpa_cli.suites import refuse_choice_on_held_out, refuse_held_out
from vgpa_cli.teachers.bench_trial import actor_policy
from vgpa_cli.teachers.experts import PushExpert
from vgpa_cli.teachers.privileged import PrivilegedTeacher
from vgpa_cli.training.config import resolve_world
from vgpa_cli.training.methods import method_config

OUT = Path("reports/push_bench")
RECORD = Path("results/push_bench")
"""The record's copy of the bench's JSONs (and its table)."""
RECORD_DB = "sqlite:///results/vgpa-results.db"
WORKING_DB = "sqlite:///runs/push_bench.db"
REFERENCE = ("expert", "teacher", "none")
METHOD = "push-bench:"
"""How a bench evaluation's method is named in the database: `push-bench:<result name>`."""


def _acting(ex):
    return lambda obs: ex(obs["observation"])


def evaluate(policy, world: WorldConfig, args, name: str, per_trial=None,
             suite: str | None = None, *, purpose: str | None) -> dict:
    """`policy` None (and no `per_trial`): no push at all (the swallow from the start). The
    trials are stored as one evaluation (`push-bench:NAME`) with its `purpose`, which every
    caller gives: `choose push arm: NAME` (refused on held-out scenes) or None (a report)."""
    suite = suite or args.suite
    scenes = load_suite(suite)
    refuse_choice_on_held_out(scenes, purpose)
    env = StrawberryHarvestEnv(scenarios=scenes, world_config=world,
                               observer=make_observer(args.perception))
    t0 = time.perf_counter()
    pushing = policy is not None or per_trial is not None
    records = evaluate_push(env, scenes, args.trials,
                            policy or (lambda obs: np.zeros(5, np.float32)),
                            per_trial=per_trial, max_pushes=3 if pushing else 0)
    env.close()
    eid = store_push_evaluation(Store(args.db), records, scenes, args.trials, METHOD + name,
                                suite=suite, perception=args.perception,
                                world=world.to_dict(), purpose=purpose)
    return {"summary": summarise(records), "eval_s": time.perf_counter() - t0,
            "suite": suite, "eval_trials": args.trials, "perception": args.perception,
            "evaluation_id": eid}


def run_one(arm: str, seed: int, args) -> dict:
    goal = args.push_goal
    overrides = json.loads(args.config)
    if args.teacher != "scripted":
        overrides["start"] = {"imitation": {"teacher": args.teacher}}
    world = resolve_world({"task": {"push_goal": goal}})
    cfg = bench_config(args.method, seed, overrides)
    th.set_num_threads(cfg.run.torch_threads)
    name = f"{arm}-{goal}{('-' + args.tag) if args.tag else ''}-s{seed}"
    budget = (f"{args.minutes:g} min" if args.minutes else "the pipeline's trials")
    print(f"== {name}: {budget}", flush=True)
    purpose = f"choose push arm: {name}"
    info: dict = {"arm": arm, "train_s": 0.0, "trials": 0}
    per_trial = policy = None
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
        seconds = args.minutes * 60 if args.minutes else None
        policy, model, info = train_arm(arm, bench, seconds)
        save_arm(name, model, bench, cfg)
        bench.env.close()
    result = {**info, "push_goal": goal, "seed": seed, "minutes": args.minutes,
              "budget": budget, "anchor": args.anchor if arm in FINE_TUNE else None,
              "method": args.method, "config": overrides, "tag": args.tag,
              "start_from": f"{args.start}-s{seed}" if arm in FINE_TUNE else "",
              "load": os.getloadavg()[0], "workers": os.environ.get("VGPA_WORKERS", "")}
    result.update(evaluate(policy, world, args, name, per_trial, purpose=purpose))
    if arm in FINE_TUNE and FINE_TUNE[arm].get("ibrl"):  # what would ship: the RL actor
        result["actor"] = evaluate(actor_policy(actor_fn(model)), world, args,
                                   name + "-actor", purpose=purpose + " (RL actor)")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    show(result)
    return result


def bench_config(name: str, seed: int, overrides: dict):
    """The settings an arm trains with: the pipeline method's own (`--method`, its row's
    nets, DAgger's and the fine-tuning's budgets, on the `default` preset), `overrides` (parts
    as JSON) on top — a bench variant, such as another teacher, is not that method."""
    return method_config(name, "default", seed=seed).replace(**overrides)


def save_arm(name: str, model, bench: Bench, cfg) -> None:
    """The trained actor (a fine-tuning start for other arms, the report's policy) and
    DAgger's labels."""
    if not hasattr(model, "actor") or arm_of(name) == "tqc":
        return
    OUT.mkdir(parents=True, exist_ok=True)
    th.save({"actor": model.actor.state_dict(), "config": cfg.to_dict()}, OUT / f"{name}.pt")
    if bench.labels is not None and len(bench.labels):
        np.savez_compressed(OUT / f"{name}.labels.npz", **bench.labels.arrays())


def arm_of(name: str) -> str:
    return next(a for a in sorted((*ARMS, *REFERENCE), key=len, reverse=True)
                if name.startswith(a + "-"))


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


def report(name: str, args) -> None:
    """After the choice: the saved arm's actor on the held-out suite × trials, stored (no
    purpose: a report) and printed alone."""
    saved = OUT / f"{name}.json"
    if not saved.is_file():
        raise SystemExit(f"error: no bench result {saved}")
    result = json.loads(saved.read_text())
    world = resolve_world({"task": {"push_goal": result["push_goal"]}})
    cfg = bench_config(result.get("method", args.method), result["seed"], result["config"])
    bench = Bench.make(cfg, world, log=lambda *_: None)
    bench.start = {"actor": th.load(OUT / f"{name}.pt", weights_only=False)["actor"]}
    out = evaluate(start_policy(bench), world, args, name, suite=args.report_suite,
                   purpose=None)
    bench.env.close()
    result.setdefault("reports", {})[args.report_suite] = out
    saved.write_text(json.dumps(result, indent=1) + "\n")
    print(f"   {name} on {args.report_suite} (report): {_cells(out['summary'])}", flush=True)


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
    if "actor" in r:
        print(f"   RL actor alone: {r['actor']['suite']} {_cells(r['actor']['summary'])}",
              flush=True)


def _trials(store: Store, eid: int, seed: int):
    """An evaluation's trials, keyed by seed too (pooling seeds pairs (seed, scene, trial))."""
    df = store.trials_frame([eid])
    return df.assign(scenario_id=f"s{seed}:" + df["scenario_id"])


def recorded(store: Store, path: Path, r: dict, name: str, purpose: str) -> int:
    """The id of bench result `name`'s evaluation in `store`: the finished one of method
    `push-bench:NAME` and `purpose`, which the JSON's `evaluation_id` (`r`) must be."""
    ids = [e.id for e in store.list_evaluations()
           if e.finished and e.method == METHOD + name and e.purpose == purpose]
    if not ids:
        raise VgpaError(f"{path}: no finished evaluation {METHOD}{name} ('{purpose}') in "
                        f"{store.url}")
    if r.get("evaluation_id") not in ids:
        raise VgpaError(f"{path}: its evaluation_id {r.get('evaluation_id')} is not "
                        f"{METHOD}{name} in {store.url}, where that is eval:"
                        f"{', eval:'.join(map(str, ids))}")
    return int(r["evaluation_id"])


def table(args) -> None:
    """Every arm on val (mean over seeds, each seed's), and each fine-tuning arm against its
    own start trial by trial: per seed and pooled over seeds. The JSONs of `--json-dir`, the
    trials of `--db`, each evaluation checked to be what its JSON says (`recorded`)."""
    store = Store(args.db, create=False)
    folder = Path(args.json_dir)
    groups: dict[tuple, list[dict]] = {}
    for f in sorted(folder.glob("*.json")):
        r = json.loads(f.read_text())
        if "evaluation_id" not in r:  # before issue 31: not recorded trial by trial
            continue
        purpose = f"choose push arm: {f.stem}"
        recorded(store, f, r, f.stem, purpose)
        groups.setdefault((r["arm"], r["push_goal"], r.get("tag", "")), []).append(r)
        if "actor" in r:
            recorded(store, f, r["actor"], f.stem + "-actor", purpose + " (RL actor)")
            groups.setdefault((r["arm"], r["push_goal"], (r.get("tag", "") + " actor").strip()),
                              []).append({**r, **r["actor"]})

    def mean(rs, level, key="harvest"):
        return float(np.nanmean([r["summary"][level][key] for r in rs]))

    lines = ["# Push bench (issue 31)", "",
             f"π_push alone, the scripted swallow after it, on `{args.suite}` × "
             f"{args.trials} trials (state perception): the split every arm is chosen on. "
             "Mean over seeds (each seed's in brackets). The held-out suite is not read here.",
             "", "| arm | sub-goal | seeds | budget | val slight / moderate / dense / **all** |"
             " pushes reaching the sub-goal | hand-overs in the set | train min | load |",
             "|---|---|---:|---|---|---:|---:|---:|---:|"]
    order = {a: i for i, a in enumerate((*REFERENCE, *ARMS))}
    by_name: dict[str, dict] = {}
    for (arm, goal, tag), rs in sorted(groups.items(), key=lambda kv: (
            order.get(kv[0][0], 99), kv[0][2])):
        rs = sorted(rs, key=lambda r: r["seed"])
        for r in rs:
            by_name[f"{arm}-{goal}{('-' + tag) if tag else ''}-s{r['seed']}"] = r
        cells = " / ".join(f"{100 * mean(rs, lv):.1f}" for lv in LEVELS)
        each = "/".join(f"{100 * r['summary']['all']['harvest']:.0f}" for r in rs)
        lines.append(
            f"| {arm}{(' ' + tag) if tag else ''} | {goal} | {len(rs)} | {rs[0].get('budget', '')} "
            f"| {cells} / **{100 * mean(rs, 'all'):.1f}** ({each}) | "
            f"{100 * mean(rs, 'all', 'reached_true'):.1f} | "
            f"{100 * mean(rs, 'all', 'handover_in_set'):.1f} | "
            f"{np.mean([r.get('train_s', 0) for r in rs]) / 60:.1f} | "
            f"{np.mean([r.get('load', 0) for r in rs]):.1f} |")
    lines += ["", "Each fine-tuning arm against its own start, trial by trial on the same val "
              "scenes and trials (A = the arm, B = its start): the paired difference in "
              "harvest with its 95 % interval (Newcombe, scene-clustered), the discordant "
              "trials (A only / B only) and McNemar's exact p.", "",
              "| arm | vs start | seeds | level | A | B | A − B [95 % CI] | A only / B only | "
              "McNemar p | verdict |", "|---|---|---:|---|---:|---:|---|---:|---:|---|"]
    for (arm, goal, tag), rs in sorted(groups.items()):
        rs = [r for r in rs if r.get("start_from")]
        if not rs or arm not in FINE_TUNE:
            continue
        pairs = [(r, by_name.get(r["start_from"])) for r in rs]
        pairs = [(r, s) for r, s in pairs if s is not None]
        if not pairs:
            continue
        label = f"{arm}{(' ' + tag) if tag else ''}"
        start = pairs[0][0]["start_from"].rsplit("-s", 1)[0]
        runs = [(f"s{r['seed']}", [(r, s)]) for r, s in pairs] + (
            [("pooled", pairs)] if len(pairs) > 1 else [])
        for who, members in runs:
            a = _concat([_trials(store, r["evaluation_id"], r["seed"]) for r, _ in members])
            b = _concat([_trials(store, s["evaluation_id"], r["seed"]) for r, s in members])
            c = compare_trials(a, b, (label, start))
            for row in c.rows:
                if row.level not in ("dense", "all"):
                    continue
                lines.append(
                    f"| {label} | {start} | {who} | {row.level} | {100 * row.success_a:.1f} | "
                    f"{100 * row.success_b:.1f} | {100 * row.difference:+.1f} "
                    f"[{100 * row.low:+.1f}, {100 * row.high:+.1f}] | {row.a_wins} / "
                    f"{row.b_wins} | {row.mcnemar_p:.3g} | {row.verdict} |")
    Path("reports").mkdir(exist_ok=True)
    for out in (Path("reports/push_bench.md"), folder / "table.md"):
        out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _concat(frames):
    import pandas as pd

    return pd.concat(frames, ignore_index=True)


def check_choosing_suite(suite: str) -> None:
    """The split arms are chosen on must hold no held-out scene (`refuse_held_out`)."""
    refuse_held_out(load_suite(suite), f"choosing a push arm (--suite {suite})")


def main() -> None:
    try:
        _main()
    except VgpaError as e:  # a user's error: one line, exit 2, as the CLI does
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def _main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", choices=(*ARMS, *REFERENCE))
    ap.add_argument("--push-goal", default="chain", choices=("band", "chain"))
    ap.add_argument("--teacher", default="scripted", choices=("scripted", "privileged"),
                    help="DAgger's push expert (start.imitation.teacher)")
    ap.add_argument("--start", default="", help="a fine-tuning arm's saved imitation start: "
                    "the result name without -sSEED (e.g. dagger-chain-scripted)")
    ap.add_argument("--anchor", type=float, default=ANCHOR,
                    help="a fine-tuning arm's TD3+BC weight on its start (0: none)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--minutes", type=float, default=0.0,
                    help="a wall-clock budget (0: the pipeline's trial budget, for "
                         + ", ".join(PIPELINE_BUDGET) + ")")
    ap.add_argument("--method", default="vgpa-ibrl",
                    help="the pipeline whose push the bench models: its settings (nets, budgets)")
    ap.add_argument("--config", default="{}",
                    help='settings on top, as JSON parts (e.g. \'{"low": {"net": [256, 256]}}\')')
    ap.add_argument("--tag", default="", help="a name for this variant in the table")
    ap.add_argument("--suite", default="scenarios/val",
                    help="where arms are judged and chosen: the validation split")
    ap.add_argument("--report-suite", default="scenarios/test",
                    help="the reported row's suite (read only by --report, after the choice)")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--perception", default="state")
    ap.add_argument("--db", default=None,
                    help=f"where evaluations are written ({WORKING_DB}) or, with --table, "
                         f"read (default then the record, {RECORD_DB})")
    ap.add_argument("--table", action="store_true",
                    help="the table of --json-dir's results, their trials from --db")
    ap.add_argument("--json-dir", default=str(RECORD),
                    help="with --table: the folder of bench JSONs (default the record's)")
    ap.add_argument("--report", default="", metavar="NAME",
                    help="after the choice: a saved arm's actor on --report-suite")
    args = ap.parse_args()
    Path("runs").mkdir(exist_ok=True)
    args.db = args.db or (RECORD_DB if args.table else WORKING_DB)
    if args.table:
        table(args)
        return
    if args.report:
        report(args.report, args)
        return
    if not args.arm:
        ap.error("--arm is required (or --table, --report)")
    check_choosing_suite(args.suite)  # before anything trains
    if not args.minutes and args.arm not in (*PIPELINE_BUDGET, *REFERENCE):
        ap.error(f"--arm {args.arm} needs --minutes (no trial budget)")
    for seed in (int(s) for s in args.seeds.split(",")):
        run_one(args.arm, seed, args)


if __name__ == "__main__":
    main()
