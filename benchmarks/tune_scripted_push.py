"""Tune the `scripted-push` baseline on the training suite (issue 12).

Every plan of a grid over push axis, rim height, overshoot, how far off-axis an obstacle may
hang and still be pushed, and which obstacles count, on every training scene × 3 trials with
state perception; plans ranked by success. The winner's parameters are what
`vgpa_cli.teachers.scripted.TUNED_PUSH_PLAN` holds (by hand, with this report beside it).
Writes `reports/tune_scripted_push.{json,md}`.

    python benchmarks/tune_scripted_push.py [--suite scenarios/train] [--trials 3]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import vgpa_cli  # noqa: F401
from vgpa_cli.teachers.scripted import TUNED_PUSH_PLAN
from vgpa_cli.evaluation.tuning import push_grid, tune_push_plan
from vgpa_cli.scenarios.io import load_suite


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="scenarios/train")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--perception", default="state")
    ap.add_argument("--out", default="reports/tune_scripted_push")
    args = ap.parse_args()
    scenarios = load_suite(args.suite)
    plans = push_grid(axis=("x", "y"), rim=(0.0, 0.5), overshoot=(0.002, 0.007, 0.012, 0.017),
                      push_within=(0.040, 0.028, 0.024), targets=("reachable", "all"))
    t0 = time.perf_counter()

    def show(score):
        print(f"{100 * score.success:5.1f} %  " + " ".join(
            f"{k} {100 * v:5.1f}" for k, v in score.by_level.items()) + f"  {score.plan}",
            flush=True)

    ranked = tune_push_plan(scenarios, plans, args.trials, args.perception, on_plan=show)
    best = ranked[0]
    doc = {"suite": args.suite, "trials": args.trials, "perception": args.perception,
           "scenes": len(scenarios), "seconds": time.perf_counter() - t0,
           "best": best.plan.to_dict(), "shipped": TUNED_PUSH_PLAN.to_dict(),
           "shipped_is_best": best.plan == TUNED_PUSH_PLAN,
           "ranking": [{"plan": s.plan.to_dict(), "success": s.success, "by_level": s.by_level}
                       for s in ranked]}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [f"# Scripted push tuned on {args.suite} ({len(scenarios)} scenes × {args.trials} "
             f"trials, {args.perception} perception)", "",
             "| rank | success % | slight | moderate | dense | axis | rim | overshoot (mm) | "
             "push within (mm) | targets |", "|---:|---:|---:|---:|---:|---|---:|---:|---:|---|"]
    for i, s in enumerate(ranked[:15], 1):
        p = s.plan
        lines.append(f"| {i} | {100 * s.success:.1f} | " + " | ".join(
            f"{100 * s.by_level.get(k, float('nan')):.1f}" for k in ("slight", "moderate", "dense"))
            + f" | {p.axis} | {p.rim} | {1000 * p.overshoot:.0f} | {1000 * p.push_within:.0f} |"
            f" {p.targets} |")
    lines += ["", f"shipped `TUNED_PUSH_PLAN` is the best: {doc['shipped_is_best']}"]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
