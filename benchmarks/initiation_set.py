"""The grasp's initiation set, measured and fitted (issue 20; docs/design.md §5 "Skill chaining").

Samples hand-over states from the scripted push family on the training suite (the tuned
push's own hand-overs, random cuts of every plan's push, cuts followed by random actions),
runs the tuned scripted swallow replanned at every step (`teachers.experts.SwallowExpert`: the
push bench's swallow and the expert π_grasp imitates), the tuned plan's swallow as planned once
(`ScriptedSwallow`) and the shipped policy's learnt π_grasp from each, and
fits the `chain` box (`envs.chaining`) to them: the box reaching 95 % scripted-swallow
harvests among the states it passes that passes most of the tuned push's hand-overs. The
same sampling on the held-out suite then *checks* the fitted box (never fits it).

Writes `reports/initiation_set.{json,md}` (the fit, its precision and recall on both suites,
the runner-up boxes) and `reports/initiation_set_rows.json.gz` (every sampled state).

    python benchmarks/initiation_set.py [--train scenarios/train] [--test scenarios/test]
"""

from __future__ import annotations

import argparse
import gzip
import json
import time
from pathlib import Path

import numpy as np

import vgpa_cli  # noqa: F401
from vgpa_cli.teachers.scripted import ScriptedSwallow
from vgpa_cli.config import TaskConfig
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.evaluation.initiation import (
    ChainBox, Sampler, fit_chain_test, plan_family_for_sampling, sample_handovers, score_box,
)
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.suites import check_training_suite


class ActorGrasp:
    """A learnt π_grasp acting alone from the state it is handed."""

    name = "learnt-grasp"

    def __init__(self, actor) -> None:
        self.actor = actor

    def begin_trial(self, env) -> None:
        pass

    def act(self, env, obs):
        from vgpa_cli.policy.observation import scale_obs

        return self.actor({k: v[None] for k, v in scale_obs(obs).items()})


def grasps(with_learnt: bool) -> dict:
    from vgpa_cli.teachers.experts import ExpertController, SwallowExpert

    out = {"scripted": lambda: ExpertController(SwallowExpert), "planned": ScriptedSwallow}
    if with_learnt:
        from vgpa_cli.methods.vgpa.pretrained import load_pretrained_controller
        from vgpa_cli.envs import rewards as R

        actor = load_pretrained_controller().actors[R.GRASP]
        out["learnt"] = lambda: ActorGrasp(actor)
    return out


def sample(suite: Path, seed: int, with_learnt: bool, plans) -> list[dict]:
    scenes = load_suite(suite)
    env = StrawberryHarvestEnv(scenarios=scenes)
    sampler = Sampler(env, grasps(with_learnt), np.random.default_rng(seed))
    t0 = time.perf_counter()
    rows = sample_handovers(scenes, sampler, plans, on_plan=lambda i, n: print(
        f"  {suite}: plan {i + 1}/{len(plans)}, {n} states, {time.perf_counter() - t0:.0f} s",
        flush=True))
    env.close()
    return rows


def summary(rows: list[dict], box: ChainBox, stay_put: float) -> dict:
    out = {"scripted": score_box(box, rows, stay_put).to_dict()}
    for grasp in ("planned", "learnt"):
        if rows and grasp in rows[0]:
            out[grasp] = score_box(box, rows, stay_put, grasp=grasp).to_dict()
    tuned = [r for r in rows if r["kind"] == "handover" and r["plan"] == 0]
    out["tuned_handovers"] = len(tuned)
    out["tuned_handover_harvest"] = float(np.mean([r["scripted"] for r in tuned])) if tuned else 0
    out["states"] = len(rows)
    out["harvest_rate_all_states"] = float(np.mean([r["scripted"] for r in rows]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", default="scenarios/train")
    ap.add_argument("--test", default="scenarios/test")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-learnt", action="store_true", help="only the scripted swallow")
    ap.add_argument("--out", default="reports/initiation_set")
    ap.add_argument("--refit", action="store_true",
                    help="fit again on the states the last run sampled (no new rollouts)")
    args = ap.parse_args()
    check_training_suite(load_suite(args.train), args.train)
    plans = plan_family_for_sampling()
    stay_put = TaskConfig().stay_put
    out = Path(args.out)
    rows_file = out.parent / (out.name + "_rows.json.gz")
    if args.refit:  # the states sampled before, fitted again (e.g. over a wider grid)
        with gzip.open(rows_file, "rt") as f:
            saved = json.load(f)
        train, test = saved["train"], saved["test"]
    else:
        train = sample(Path(args.train), args.seed, not args.no_learnt, plans)
        test = sample(Path(args.test), args.seed + 1, not args.no_learnt, plans)
    ranked = fit_chain_test(train, stay_put)
    best = ranked[0]
    default = TaskConfig()
    shipped = ChainBox(tuple(default.chain_offset), tuple(default.chain_along),
                       default.chain_across, default.chain_clear)
    doc = {"fit": best.to_dict(), "train": summary(train, best.box, stay_put),
           "test": summary(test, best.box, stay_put),
           "default_box": {"train": summary(train, shipped, stay_put),
                           "test": summary(test, shipped, stay_put), **shipped.as_task()},
           "runners_up": [s.to_dict() for s in ranked[1:15]], "plans": len(plans)}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=2) + "\n")
    if not args.refit:
        with gzip.open(rows_file, "wt") as f:
            json.dump({"train": train, "test": test}, f)
    lines = ["# The grasp's initiation set (issue 20)", "",
             f"{len(train)} sampled states on {args.train}, {len(test)} on {args.test} "
             f"({len(plans)} push plans). Fit on the training suite only.", "",
             "| box | suite | precision (swallow) | recall (tuned hand-overs) | passed | "
             "precision (plan's swallow) | precision (learnt grasp) |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for name, key in (("fitted", None), ("TaskConfig default", "default_box")):
        for split in ("train", "test"):
            s = doc[key][split] if key else doc[split]
            extra = [s.get(g, {}).get("precision") for g in ("planned", "learnt")]
            lines.append(f"| {name} | {split} | {100 * s['scripted']['precision']:.1f} % | "
                         f"{100 * s['scripted']['recall']:.1f} % | {s['scripted']['passed']} | "
                         + " | ".join("–" if v is None else f"{100 * v:.1f} %" for v in extra)
                         + " |")
    lines += ["", f"fitted: {json.dumps(best.box.as_task())}",
              f"default: {json.dumps(shipped.as_task())}"]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
