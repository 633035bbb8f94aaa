"""Where a training's wall time goes (issue 31): one `vgpa train` under py-spy, by phase.

Runs `vgpa train --method M --seed S` (the `default` preset) under `py-spy record
--subprocesses` (the trial workers included) and sorts every sample of the training
process by the phase it was in — the start's DAgger rollouts, behaviour cloning, the
fine-tuning's trials and gradient steps, Algorithm 1's episodes, its updates, the per-epoch
validation, checkpoints, database writes — and, inside each, by what the innermost frame
was doing (the simulator's Python and physics, perception, torch, SB3, the database). Writes
`reports/profile-M.json` and `.md`, and prints the table with the wall time.

Alone on the machine, or the table says what ran beside it (the load average is recorded):

    python benchmarks/profile_training.py --method vgpa-ibrl --seed 0
    python benchmarks/profile_training.py --analyse runs/profile-vgpa-ibrl.json   # a profile

Needs py-spy (`pip install py-spy`). Timings on a noisy 2-core machine: compare shares and
ratios, not seconds across runs.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import time
from pathlib import Path

PHASES = (  # (frame names on the stack, all of them → phase), the first match wins
    (("finetune_push", "train_after_episode"), "start: fine-tuning, gradient steps"),
    (("finetune_push", "validate"), "start: fine-tuning, its validation"),
    (("finetune_push", "pretrain_critic"), "start: fine-tuning, critic pretraining"),
    (("finetune_push",), "start: fine-tuning, trials"),
    (("initialise_low_level", "bc_fit"), "start: DAgger, behaviour cloning"),
    (("initialise_low_level", "pretrain_critic"), "start: critic pretraining"),
    (("initialise_low_level",), "start: DAgger rollouts"),
    (("validate",), "Algorithm 1: per-epoch validation"),
    (("optimise",), "Algorithm 1: updates"),
    (("run_episode",), "Algorithm 1: episodes"),
    (("save_checkpoint",), "checkpoints"),
    (("record_episode",), "database writes"),
    (("record_epoch",), "database writes"),
    (("build_agent",), "building the agent"),
    (("_process_worker",), "a trial worker (forked)"),
)
WHERE = (  # (substring of the innermost frames' file, category), innermost first
    ("/torch/", "torch (network passes, Adam)"),
    ("sqlalchemy", "database"),
    ("vgpa_cli/perception", "perception / observer"),
    ("vgpa_cli/envs/observers", "perception / observer"),
    ("vgpa_cli/sim", "simulator (Python + physics calls)"),
    ("vgpa_cli/envs", "env Python"),
    ("vgpa_cli/teachers", "teachers (experts) Python"),
    ("stable_baselines3", "SB3 (replay, HER)"),
)


def analyse(path: Path) -> dict:
    d = json.loads(path.read_text())
    frames = d["shared"]["frames"]
    phase = collections.Counter()
    where = collections.Counter()
    for prof in d["profiles"]:
        for s, w in zip(prof["samples"], prof["weights"]):
            names = {frames[i]["name"] for i in s}
            files = [frames[i].get("file", "") for i in reversed(s)]
            p = next((label for need, label in PHASES if all(n in names for n in need)),
                     "other (imports, setup, waiting)")
            c = next((label for f in files for key, label in WHERE if key in f), "other Python")
            phase[p] += w
            where[(p, c)] += w
    total = sum(phase.values())
    return {"profile": str(path), "seconds": total,
            "phases": {p: v / total for p, v in phase.most_common()},
            "inside": {f"{p} | {c}": v / total for (p, c), v in where.most_common(30)}}


def markdown(r: dict, title: str) -> str:
    lines = [f"# {title}", "", f"{r['seconds'] / 60:.1f} min of samples"
             + (f" (wall {r['wall_s'] / 60:.1f} min, load {r.get('load', '?')})"
                if "wall_s" in r else ""), "", "| phase | share |", "|---|---:|"]
    lines += [f"| {p} | {100 * v:.1f} % |" for p, v in r["phases"].items()]
    lines += ["", "| phase · innermost | share |", "|---|---:|"]
    lines += [f"| {k} | {100 * v:.1f} % |" for k, v in r["inside"].items()]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--method", default="vgpa-ibrl")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--db", default="sqlite:///runs/profile.db")
    ap.add_argument("--analyse", default="", help="only analyse this speedscope file")
    ap.add_argument("--out", default="reports")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.analyse:
        r = analyse(Path(args.analyse))
    else:
        Path("runs").mkdir(exist_ok=True)
        prof = Path("runs") / f"profile-{args.method}.json"
        cmd = ["py-spy", "record", "--subprocesses", "-r", "20", "-f", "speedscope", "-o",
               str(prof), "--", sys.executable, "-m", "vgpa_cli.cli.app", "train", "--method",
               args.method, "--preset", args.preset, "--seed", str(args.seed), "--db", args.db]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        r = {**analyse(prof), "wall_s": time.perf_counter() - t0, "load": os.getloadavg()[0]}
    name = f"profile-{args.method}"
    (out / f"{name}.json").write_text(json.dumps(r, indent=1) + "\n")
    text = markdown(r, f"Where {args.method}'s training time goes")
    (out / f"{name}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
