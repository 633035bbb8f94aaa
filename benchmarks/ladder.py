"""The learnability ladder (issue 32): where reward alone stops learning the push.

For each learner × rung × seed: π_push trained by reward alone on the rung's training split
(`scenarios/ladder/RUNG/train`) for an equal env-step budget (`--steps` push steps of
training trials; `vgpa_cli.methods.imitation.ladder.train_on_rung`), its success curve
against env steps (greedy, on 12 of the rung's val scenes every `--validate-every` training
trials and at the end: sub-goal reached, with `--curve-harvest` the harvest too), then
evaluated on the rung's whole val split × `--trials` with the tuned scripted swallow after
its pushes (the push bench's trial, `vgpa_cli.evaluation.push_bench`): the share of pushes
reaching the chained sub-goal and the harvest. Every evaluation is a record in `--db` (purpose
"ladder: LEARNER on RUNG": a measurement, not a choice). The held-out splits are not read:
the learners are judged on each rung's val split, so a `--ladder` whose val or train split
holds a held-out scene (by content, whatever its label) is refused with one line and exit
code 2 before anything trains.

Learners: `ddpg` (the paper's DDPG + HER + PAES), `ddpg-nopaes` (a fixed Gaussian), `td3` (TD3's critic at DDPG's nets and γ), `tqc-zoo` and `tqc-ddpg` (TQC at rl-zoo3's settings, at DDPG's),
`tqc` (sb3-contrib's TQC + HER, rl-zoo3's FetchPush settings; needs sb3-contrib),
`sac-rlpd` (SAC + HER, RLPD's critics without its expert half). Rungs: `stand`,
`peduncle`, `slight`, `moderate`, `dense` (`vgpa_cli.scenarios.ladder`).

With each result, the diagnostics (`vgpa_cli.evaluation.ladder_diagnostics`): the share of
training trials whose cup touched the obstacle, the success share of HER-relabelled and
real transitions in the learner's buffer, the critic's error against Monte-Carlo returns
on greedy val rollouts, and the share of explored states from which the tuned push reaches
the sub-goal (privileged, diagnostic only); and `demonstrations: 0`, `scripted_actions: 0`,
counted and asserted.

    python benchmarks/ladder.py --learners ddpg,sac-rlpd --rungs stand,peduncle --steps 20000
    python benchmarks/ladder.py --learners tqc --rungs dense --steps 20000 --seeds 0,1
    python benchmarks/ladder.py --learners expert,none --rungs stand,peduncle   # references
    python benchmarks/ladder.py --table      # reports/ladder.md and a curve PNG per rung

Each (learner, rung, seed, budget) writes `reports/ladder/LEARNER-RUNG-sSEED-STEPS.json` and the same under
`results/ladder/` (the record the table reads); its val trials are an evaluation of `--db`,
copied into the record (`results/vgpa-results.db`) as it is made, and the JSON carries the
record's id (`working_evaluation`: the working database's). One at a time; trials in one
forked worker per core (`VGPA_WORKERS`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import vgpa_cli  # noqa: F401
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.observers import make_observer
from vgpa_cli.evaluation.push_bench import (
    evaluate_push,
    store_push_evaluation,
    summarise,
)
from vgpa_cli.methods.imitation.ladder import LEARNERS, train_on_rung
from vgpa_cli.methods.imitation.bench import Bench
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.ladder import RUNGS
from vgpa_cli.suites import refuse_held_out
from vgpa_cli.training.config import resolve_world
from vgpa_cli.training.methods import method_config

OUT = Path("reports/ladder")
RECORD = Path("results/ladder")
RECORD_DB = "sqlite:///results/vgpa-results.db"
"""Every evaluation is copied here as it is made, and its JSON carries this id (issue 37)."""
METHOD = "ladder:"
"""A ladder evaluation's method in the database: `ladder:LEARNER`."""
REFERENCE = ("expert", "none")
"""Rows with no training, for each rung's scale: the tuned reactive push (privileged
teacher of the imitation arms: what the push + swallow can do on the rung) and no push at
all (the swallow from the start: what the rung asks of a push)."""
PUSH_GOAL = "chain"
"""The sub-goal everywhere: the grasp's initiation set."""


def ladder_config(rung: str, seed: int, ladder: Path, method: str = "vgpa"):
    """The paper's method's settings (`default` preset) on the rung's training split (its
    val split beside it is where the bench validates)."""
    return method_config(method, "default", seed=seed).replace(
        run={"scenarios": str(ladder / rung / "train")})


def run_reference(ref: str, rung: str, args) -> dict:
    """A reference row on the rung's val split (module doc of `REFERENCE`)."""
    from vgpa_cli.teachers.experts import PushExpert

    world = resolve_world({"task": {"push_goal": PUSH_GOAL}})
    print(f"== {ref}-{rung}: no training", flush=True)
    if ref == "expert":
        ex = PushExpert(world)
        policy = lambda obs: ex(obs["observation"])  # noqa: E731
    else:
        policy = None
    result = {"learner": ref, "rung": rung, "seed": 0, "budget_steps": 0, "env_steps": 0,
              "reference": True, "load": os.getloadavg()[0],
              "eval": evaluate(policy, world, args, ref, rung)}
    a = result["eval"]["summary"]["all"]
    result.update(sub_goal_reached=a["reached_true"], harvest=a["harvest"])
    _write(f"{ref}-{rung}", result)
    print(f"   {ref} on {rung}: sub-goal {_pct(a['reached_true'])} %, harvest "
          f"{_pct(a['harvest'])} %", flush=True)
    return result


def _write(name: str, result: dict) -> None:
    for folder in (OUT, RECORD):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")


def run_one(learner: str, rung: str, seed: int, args) -> dict:
    name = f"{learner}-{rung}-s{seed}-{args.steps}"  # a budget is its own record
    print(f"== {name}: {args.steps} env steps", flush=True)
    world = resolve_world({"task": {"push_goal": PUSH_GOAL}})
    cfg = ladder_config(rung, seed, Path(args.ladder), args.method)
    bench = Bench.make(cfg, world, log=print if args.verbose else (lambda *_: None))
    bench.swallow_curve = args.curve_harvest
    bench.validate_every = args.validate_every
    policy, _, result = train_on_rung(learner, bench, args.steps)
    bench.env.close()
    result.update(rung=rung, seed=seed, method=args.method, push_goal=PUSH_GOAL,
                  load=os.getloadavg()[0], workers=os.environ.get("VGPA_WORKERS", ""))
    result["eval"] = evaluate(policy, world, args, learner, rung)
    a = result["eval"]["summary"]["all"]
    result.update(sub_goal_reached=a["reached_true"], harvest=a["harvest"])
    _write(name, result)
    show(result)
    return result


def evaluate(policy, world, args, learner: str, rung: str) -> dict:
    suite = str(Path(args.ladder) / rung / "val")
    scenes = load_suite(suite)
    if args.val_scenes:
        scenes = scenes[: args.val_scenes]
    env = StrawberryHarvestEnv(scenarios=scenes, world_config=world,
                               observer=make_observer(args.perception))
    t0 = time.perf_counter()
    records = evaluate_push(env, scenes, args.trials,
                            policy or (lambda obs: np.zeros(5, np.float32)),
                            max_pushes=3 if policy is not None else 0)
    env.close()
    working = Store(args.db)
    eid = store_push_evaluation(working, records, scenes, args.trials, METHOD + learner,
                                suite=suite, perception=args.perception,
                                world=world.to_dict(), purpose=f"ladder: {learner} on {rung}")
    recorded = Store(RECORD_DB).copy_from(working, evaluation_ids=[eid])["evaluation_ids"][eid]
    return {"summary": summarise(records), "eval_s": time.perf_counter() - t0, "suite": suite,
            "scenes": len(scenes), "eval_trials": args.trials, "perception": args.perception,
            "evaluation_id": recorded, "working_evaluation": f"{args.db}:eval:{eid}"}


_NO_DIAGNOSTICS = dict.fromkeys(("contact_share", "her_positive", "real_positive",
                                 "critic_mean_error", "critic_abs_error", "reachable_start",
                                 "reachable_visited"))


# Re-reading the record's older rows (issue 38). Before the buffer recorded which row it
# relabelled, the shares were read by position, assuming the relabelled rows come first;
# SB3 2.9's HerReplayBuffer.sample puts the real ones first (a batch is (1 − h)·B real rows,
# then h·B relabelled, h = 1 − 1/(1 + n_sampled_goal) = 0.8 at the ladder's 4). So the old
# "real" share (the last (1 − h)·B rows) was the relabelled rows' share, and the old "HER"
# share (the first h·B rows) a mix: ((1 − h)·real + (2h − 1)·her) / h, solved for real.
OLD_HER_RATIO = 0.8
OLD_GAMMA = {"ddpg": 0.98, "ddpg-nopaes": 0.98, "tqc": 0.95}  # the older rows' learners


def reread(learner: str, d: dict) -> tuple[dict, bool]:
    """The diagnostics as they measure what they say: new rows as stored (their shares from
    the buffer's own record, `critic_mean_error_normalised` beside the raw error), older rows
    re-read (module comment above). Returns (diagnostics, re-read or not)."""
    if d.get("critic_mean_error_normalised") is not None or d.get("her_positive") is None:
        return d, False
    h, positional_her, positional_real = OLD_HER_RATIO, d["her_positive"], d["real_positive"]
    her = positional_real
    real = (h * positional_her - (2 * h - 1) * her) / (1 - h)
    out = {**d, "her_positive": her, "real_positive": min(1.0, max(0.0, real))}
    from vgpa_cli.evaluation.ladder_diagnostics import REWARD_RANGE  # the new rows' scale

    gamma = OLD_GAMMA.get(learner)
    if gamma is not None and d.get("critic_mean_error") is not None:
        out["critic_mean_error_normalised"] = d["critic_mean_error"] * (1 - gamma) / REWARD_RANGE
    return out, True


def _num(x) -> str:
    return "–" if x is None else f"{x:.0f}"


def _pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.1f}"


def show(r: dict) -> None:
    d = r["diagnostics"]
    print(f"   {r['learner']} on {r['rung']}: sub-goal {_pct(r['sub_goal_reached'])} %, harvest "
          f"{_pct(r['harvest'])} % | {r['env_steps']} env steps, {r['trials']} trials, "
          f"{r['s_per_1000_steps']:.0f} s / 1000 steps | contact {_pct(d['contact_share'])} %, "
          f"HER+ {_pct(d['her_positive'])} %, critic err {d['critic_mean_error']}, reachable "
          f"{_pct(d['reachable_visited'])} %", flush=True)


def table(args) -> None:
    """reports/ladder.md (learner × rung, mean over seeds) and reports/ladder/curve-RUNG.png,
    from the record (results/ladder/)."""
    rs = [json.loads(f.read_text()) for f in sorted(RECORD.glob("*.json"))]
    groups: dict[tuple[str, str, int], list[dict]] = {}
    for r in rs:  # a budget is its own row: runs of other budgets are not pooled
        groups.setdefault((r["learner"], r["rung"], r["budget_steps"]), []).append(r)

    def mean(v):
        v = [x for x in v if x is not None and not (isinstance(x, float) and np.isnan(x))]
        return float(np.mean(v)) if v else None

    lines = ["# The learnability ladder (issue 32)", "",
             "π_push by reward alone, on each rung's training split, at an env-step budget; "
             "evaluated on the rung's val split with the scripted swallow (state perception). "
             "Mean over seeds. Diagnostics: contact = training trials whose cup touched the "
             "obstacle; HER+ / real+ = success share of relabelled / real transitions in the "
             "buffer; critic = Q − G (mean signed / absolute) on greedy val rollouts; "
             "reachable = explored push states from which the tuned push reaches the "
             "sub-goal (first state of a push / later ones). No demonstration and no "
             "scripted action in any training (counted). The critic's error is also given as "
             "a fraction of the return's range, (Q − G)·(1 − γ)/(r_max − r_min), so learners "
             "of different γ compare. Rows marked re-read were measured before the buffer "
             "recorded which row it relabelled: their shares were read by position with the "
             "relabelled rows assumed first, where SB3 puts the real ones first, and are "
             "re-read here (benchmarks/ladder.py, `reread`).", "",
             "| learner | rung | seeds | env steps | sub-goal % | harvest % | contact % | "
             "HER+ % | real+ % | critic Q−G | critic abs | reachable start / visited % | "
             "s per 1000 steps | critic (Q−G)·(1−γ)/range % | diagnostics |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|"]
    order = {x: i for i, x in enumerate((*REFERENCE, *LEARNERS))}
    rung_order = {x: i for i, x in enumerate(RUNGS)}
    for (learner, rung, _), g in sorted(groups.items(), key=lambda kv: (
            rung_order.get(kv[0][1], 9), kv[0][2], order.get(kv[0][0], 9))):
        read = [reread(learner, r.get("diagnostics") or _NO_DIAGNOSTICS) for r in g]
        d, again = [x for x, _ in read], any(flag for _, flag in read)
        ce, ca = mean([x["critic_mean_error"] for x in d]), mean([x["critic_abs_error"] for x in d])
        cn = mean([x.get("critic_mean_error_normalised") for x in d])
        lines.append(
            f"| {learner} | {rung} | {len(g)} | {int(mean([r['env_steps'] for r in g]))} | "
            f"{_pct(mean([r['sub_goal_reached'] for r in g]))} | "
            f"{_pct(mean([r['harvest'] for r in g]))} | "
            f"{_pct(mean([x['contact_share'] for x in d]))} | "
            f"{_pct(mean([x['her_positive'] for x in d]))} | "
            f"{_pct(mean([x['real_positive'] for x in d]))} | "
            f"{'–' if ce is None else f'{ce:+.1f}'} | {'–' if ca is None else f'{ca:.1f}'} | "
            f"{_pct(mean([x['reachable_start'] for x in d]))} / "
            f"{_pct(mean([x['reachable_visited'] for x in d]))} | "
            f"{_num(mean([r.get('s_per_1000_steps') for r in g]))} | "
            f"{'–' if cn is None else f'{100 * cn:+.1f}'} | {'re-read' if again else ''} |")
    pngs = []
    for rung in sorted({r for _, r, _ in groups}, key=lambda x: rung_order.get(x, 9)):
        trained = [r for r in rs if r["rung"] == rung and not r.get("reference")]
        if trained:
            pngs.append((rung, curve_png(rung, trained)))
    OUT.mkdir(parents=True, exist_ok=True)
    Path("reports/ladder.md").write_text("\n".join(
        lines + [f"\n![{rung}](ladder/{p.name})" for rung, p in pngs]) + "\n")
    (RECORD / "table.md").write_text("\n".join(  # the record's copy, beside its PNGs
        lines + [f"\n![{rung}]({p.name})" for rung, p in pngs]) + "\n")
    print("\n".join(lines))


def curve_png(rung: str, rs: list[dict]) -> Path:
    """Sub-goal reached (solid) and, where measured, the harvest (dashed) on the greedy
    validation against env steps, one colour per learner, one line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    colours = {x: f"C{i}" for i, x in enumerate(LEARNERS)}
    for r in sorted(rs, key=lambda r: (r["learner"], r["seed"])):
        pts = [p for p in r["curve"] if "reached" in p]
        x = [p["push_steps"] for p in pts]
        c = colours.get(r["learner"], "k")
        ax.plot(x, [p["reached"] for p in pts], "-o", ms=3, color=c,
                label=f"{r['learner']} s{r['seed']} ({r['budget_steps']} steps)")
        if any("harvest" in p for p in pts):
            ax.plot(x, [p.get("harvest", np.nan) for p in pts], "--", color=c)
    ax.set(xlabel="env steps (push steps of training trials)", ylabel="greedy val share",
           title=f"ladder rung {rung}: sub-goal reached (—), harvest (- -)", ylim=(-0.02, 1.02))
    ax.legend(fontsize=7)
    fig.tight_layout()
    for folder in (OUT, RECORD):
        folder.mkdir(parents=True, exist_ok=True)
        fig.savefig(folder / f"curve-{rung}.png", dpi=110)
    plt.close(fig)
    return RECORD / f"curve-{rung}.png"


def check_rungs(ladder: Path, rungs: list[str]) -> None:
    """Each rung's train and val splits hold no held-out scene (`refuse_held_out`): the
    ladder's learners are judged, and compared, on val."""
    for rung in rungs:
        for split in ("train", "val"):
            refuse_held_out(load_suite(ladder / rung / split),
                            f"the ladder ({ladder / rung / split})")


def main() -> None:
    try:
        _main()
    except VgpaError as e:  # a user's error: one line, exit 2, as the CLI does
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def _main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--learners", default=",".join(LEARNERS))
    ap.add_argument("--rungs", default=",".join(RUNGS))
    ap.add_argument("--steps", type=int, default=20_000,
                    help="the env-step budget: push steps of training trials, per run")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--ladder", default="scenarios/ladder")
    ap.add_argument("--method", default="vgpa", help="whose settings (nets, γ, buffer, PAES)")
    ap.add_argument("--trials", type=int, default=3, help="val trials per scene")
    ap.add_argument("--val-scenes", type=int, default=0, help="first N val scenes (0: all)")
    ap.add_argument("--perception", default="state")
    ap.add_argument("--validate-every", type=int, default=10,
                    help="training trials between two points of the curve (12 val scenes)")
    ap.add_argument("--curve-harvest", action="store_true",
                    help="the curve's validations with the scripted swallow too (slower)")
    ap.add_argument("--db", default="sqlite:///runs/ladder.db")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    Path("runs").mkdir(exist_ok=True)
    if args.table:
        table(args)
        return
    learners, rungs = args.learners.split(","), args.rungs.split(",")
    for x in learners:
        if x not in (*LEARNERS, *REFERENCE):
            ap.error(f"unknown learner {x} ({', '.join((*LEARNERS, *REFERENCE))})")
    for x in rungs:
        if x not in RUNGS:
            ap.error(f"unknown rung {x} ({', '.join(RUNGS)})")
    check_rungs(Path(args.ladder), rungs)  # before anything trains
    for rung in rungs:  # the references once (they do not train: no seed)
        for ref in (x for x in learners if x in REFERENCE):
            run_reference(ref, rung, args)
    for seed in (int(s) for s in args.seeds.split(",")):
        for rung in rungs:
            for learner in (x for x in learners if x in LEARNERS):
                run_one(learner, rung, seed, args)


if __name__ == "__main__":
    main()
