"""The whole loop's speed (issue 36): push steps per second on the ladder's rung 1, and
`vgpa --preset default` episodes per second, for this checkout and, beside it, another.

Each job is the real command in its own process (the ladder's `ddpg` and `tqc` on `stand`,
a `vgpa` training of a few epochs), so what is timed is everything a user waits for:
start-up, building the learner, the env, the updates, validation, the database. Given
`--against TREE` (a checkout of another commit, e.g. `git worktree add ../before ca376f8`),
the same jobs run from that tree too, taking turns job by job (which goes first alternates by
round), and the ratio is taken within each pair: this machine's speed drifts by up to 2x
between hours, so only ratios measured side by side mean anything.

Every job runs in a scratch folder (the trees' own `scenarios/` linked in), with a scratch
database: nothing is written to either tree's `results/` or `reports/`.

    python benchmarks/loop_speed.py                                   # this tree alone
    python benchmarks/loop_speed.py --against ../before --rounds 2    # before / after
    python benchmarks/loop_speed.py --jobs ddpg:20000,tqc:20000,vgpa:100

Writes reports/loop_speed.json and reports/loop_speed.md; prints the table. The load
average before each job is written beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JOBS = "ddpg:3000,tqc:3000,vgpa:2"


def parse_jobs(text: str) -> list[tuple[str, int]]:
    """`ddpg:3000,tqc:20000,vgpa:4` → [(kind, size)]: push steps for a ladder learner,
    epochs for `vgpa`."""
    jobs = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        kind, _, size = part.partition(":")
        if kind not in ("ddpg", "tqc", "vgpa") or not size.isdigit() or int(size) <= 0:
            raise SystemExit(f"error: bad job {part!r} (ddpg:STEPS, tqc:STEPS or vgpa:EPOCHS)")
        jobs.append((kind, int(size)))
    return jobs


def command(kind: str, size: int, tree: Path, scratch: Path) -> list[str]:
    db = f"sqlite:///{scratch}/loop.db"
    if kind == "vgpa":
        return [sys.executable, "-m", "vgpa_cli.cli.app", "train", "--method", "vgpa",
                "--preset", "default", "--seed", "0", "--db", db,
                "--runs-dir", str(scratch / "runs"),
                "--config", json.dumps({"run": {"epochs": size}})]
    return [sys.executable, str(tree / "benchmarks" / "ladder.py"), "--learners", kind,
            "--rungs", "stand", "--steps", str(size), "--seeds", "0",
            "--ladder", str(tree / "scenarios" / "ladder"), "--db", db]


def run_job(kind: str, size: int, tree: Path) -> dict:
    """One job from `tree`, timed: wall seconds, and what it did (push steps or episodes)."""
    with tempfile.TemporaryDirectory(prefix="loop-speed-") as tmp:
        scratch = Path(tmp)
        (scratch / "scenarios").symlink_to(tree / "scenarios")
        env = dict(os.environ, PYTHONPATH=str(tree))
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.run(command(kind, size, tree, scratch), cwd=scratch, env=env,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"error: {kind}:{size} from {tree} failed:\n{proc.stderr[-2000:]}")
        row = {"kind": kind, "size": size, "tree": str(tree), "wall_s": wall, "load": load}
        if kind == "vgpa":
            row.update(episodes=size * 50, per_s=size * 50 / wall, unit="episodes / s",
                       env_steps=_env_steps(scratch / "loop.db"))
        else:
            result = json.loads(next((scratch / "reports" / "ladder").glob("*.json")).read_text())
            row.update(env_steps=result["env_steps"], per_s=result["env_steps"] / wall,
                       unit="push steps / s", train_s=result.get("train_s"),
                       validate_s=result.get("validate_s"))
        return row


def _env_steps(db: Path) -> int | None:
    import sqlite3

    with sqlite3.connect(db) as c:
        row = c.execute("select env_steps from runs order by id desc limit 1").fetchone()
    return None if row is None else int(row[0] or 0)


def table(rows: list[dict], against: bool) -> str:
    lines = ["# The whole loop's speed", "",
             "| job | tree | round | wall s | rate | env steps | load before |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['kind']}:{r['size']} | {Path(r['tree']).name} | {r['round']} | "
                     f"{r['wall_s']:.1f} | {r['per_s']:.2f} {r['unit']} | "
                     f"{r.get('env_steps') or ''} | {r['load']:.2f} |")
    if against:
        lines += ["", "| job | round | this / against (rate) |", "|---|---:|---:|"]
        for (kind, size, rnd), pair in _pairs(rows).items():
            if len(pair) == 2:
                lines.append(f"| {kind}:{size} | {rnd} | **{pair['this'] / pair['against']:.2f}x** |")
    return "\n".join(lines) + "\n"


def _pairs(rows: list[dict]) -> dict:
    out: dict = {}
    for r in rows:
        out.setdefault((r["kind"], r["size"], r["round"]), {})[r["side"]] = r["per_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", default=DEFAULT_JOBS,
                    help="kind:size, comma-joined (ddpg/tqc: push steps; vgpa: epochs)")
    ap.add_argument("--against", type=Path, default=None, help="another checkout to time beside")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--out", default="reports/loop_speed")
    args = ap.parse_args()
    jobs = parse_jobs(args.jobs)
    trees = [("this", ROOT)]
    if args.against is not None:
        if not (args.against / "vgpa_cli").is_dir():
            raise SystemExit(f"error: {args.against} is not a vgpa checkout")
        trees.append(("against", args.against.resolve()))
    rows = []
    for rnd in range(1, args.rounds + 1):
        for i, (kind, size) in enumerate(jobs):
            order = trees if (rnd + i) % 2 else trees[::-1]
            for side, tree in order:
                row = run_job(kind, size, tree)
                row.update(side=side, round=rnd)
                rows.append(row)
                print(f"{side:8s} {kind}:{size} round {rnd}: {row['wall_s']:.1f} s, "
                      f"{row['per_s']:.2f} {row['unit']} (load {row['load']:.2f})", flush=True)
    text = table(rows, args.against is not None)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")
    out.with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
