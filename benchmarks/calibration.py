"""The occlusion levels' calibration (issue 12): direct picking on large samples of the
generator against the paper's Table I, and on the committed suites.

docs/design.md §3 asks the level parameters to make direct picking land near the paper's direct
picking (75.7 / 58.3 / 45.0 % at slight / moderate / dense). A 20-scene level is a small
sample, so the generator's parameters are checked on fresh samples of `--scenes` scenes per
level (test-split draws of other seeds than the committed suites'), then on the committed
suites themselves — all with state perception and 3 trials per scene (the protocol's trial
seeds). The oracle and the tuned scripted push run on the committed test suite beside it.
Writes `reports/calibration.{json,md}`.

    python benchmarks/calibration.py [--seeds 5,7] [--scenes 150]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import vgpa_cli  # noqa: F401
from vgpa_cli.teachers.baselines import make_baseline
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.evaluation.protocol import run_trial
from vgpa_cli.scenarios.generator import generate_suite
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS

PAPER_DIRECT = {"slight": 75.7, "moderate": 58.3, "dense": 45.0}
"""The paper's Table I, direct picking, per level (%)."""


def rates(scenes, controller_name: str, trials: int = 3) -> dict[str, float]:
    env = StrawberryHarvestEnv(scenarios=scenes)
    wins: dict[str, list[int]] = {lvl: [] for lvl in LEVELS}
    try:
        for s in scenes:
            controller = make_baseline(controller_name)
            for k in range(trials):
                wins[s.level].append(run_trial(env, controller, s, k).success)
    finally:
        env.close()
    return {lvl: round(100 * sum(v) / len(v), 1) for lvl, v in wins.items() if v}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="5,7", help="generator seeds of the fresh samples")
    ap.add_argument("--scenes", type=int, default=150, help="scenes per level per sample")
    ap.add_argument("--suites", default="scenarios", help="the committed train/ and test/")
    ap.add_argument("--out", default="reports/calibration")
    args = ap.parse_args()
    t0 = time.perf_counter()
    doc: dict = {"paper_direct": PAPER_DIRECT, "samples": {}, "committed": {}}
    for seed in (int(x) for x in args.seeds.split(",") if x.strip()):
        scenes = generate_suite(seed, "test", 3 * args.scenes)
        doc["samples"][f"seed {seed}"] = {"scenes": len(scenes), "direct": rates(scenes,
                                                                                 "direct")}
        print(f"sample seed {seed}: direct {doc['samples'][f'seed {seed}']['direct']}",
              flush=True)
    root = Path(args.suites)
    for split in ("train", "test"):
        scenes = load_suite(root / split)
        doc["committed"][split] = {"direct": rates(scenes, "direct")}
        print(f"committed {split}: direct {doc['committed'][split]['direct']}", flush=True)
    test = load_suite(root / "test")
    for name in ("scripted-push", "oracle"):
        doc["committed"]["test"][name] = rates(test, name)
        print(f"committed test: {name} {doc['committed']['test'][name]}", flush=True)
    doc["seconds"] = round(time.perf_counter() - t0, 1)
    direct = doc["committed"]["test"]["direct"]
    doc["within_10_points"] = all(abs(direct[lvl] - PAPER_DIRECT[lvl]) <= 10 for lvl in LEVELS)
    doc["falls_with_the_level"] = direct["slight"] > direct["moderate"] > direct["dense"]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = ["# Calibration of the occlusion levels (state perception, 3 trials per scene)", "",
             "| what | scenes | slight | moderate | dense |", "|---|---:|---:|---:|---:|",
             "| paper, direct picking | – | " + " | ".join(f"{PAPER_DIRECT[lvl]}"
                                                       for lvl in LEVELS) + " |"]
    for name, v in doc["samples"].items():
        lines.append(f"| direct, fresh sample ({name}) | {v['scenes']} | "
                     + " | ".join(f"{v['direct'][lvl]}" for lvl in LEVELS) + " |")
    for split in ("train", "test"):
        for method, r in doc["committed"][split].items():
            lines.append(f"| {method}, committed {split} suite | – | "
                         + " | ".join(f"{r[lvl]}" for lvl in LEVELS) + " |")
    lines += ["", f"direct on the test suite within ±10 points of the paper at every level: "
              f"{doc['within_10_points']}; falls with the level: {doc['falls_with_the_level']}",
              ""]
    out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
