"""Where a learnt push fails, trial by trial (issue 31: "is it the start's data, the
teacher's reach, or the fine-tuning?").

Reads the push bench's val evaluations (`--db`, default `sqlite:///runs/push_bench.db`; the
same trials are in the record once `vgpa results add` copied them): for each seed, the
fine-tuned arm (`--arm`, e.g. `ibrl-chain`), the imitation start it began from (`--start`,
e.g. `dagger-chain-scripted`), the scripted expert the start imitated (`--expert`,
`expert-chain-s0`: deterministic per trial, one evaluation for every seed) and, where there
is one, the privileged teacher (`--teacher`, `teacher-chain-s0`). Trial k of scene s is the
same world and noise in all of them, so each failure of the arm is put in exactly one class:

- **the teacher's reach**: the expert fails this trial too — imitation could not have learnt
  it from this expert (and `privileged teacher harvests` says whether a better teacher would
  have shown it);
- **the start's data**: the expert harvests it but the start does not — the imitation did
  not learn what its teacher does here;
- **the fine-tuning**: the start harvests it and the fine-tuned arm does not — reward made it
  worse here.

The start's own failures are split the same way (reach / imitation). Per level (default
`dense`) and per seed, then pooled, with the failure reasons. Writes
`reports/dense_diagnosis.md`.

    python benchmarks/dense_diagnosis.py --arm ibrl-chain --start dagger-chain-scripted
    python benchmarks/dense_diagnosis.py --arm ibrl-chain --suffix=-actor --level all
"""

from __future__ import annotations

import argparse
import collections
import re
from pathlib import Path

import pandas as pd

import vgpa_cli  # noqa: F401
from vgpa_cli.db.store import Store

PREFIX = "push-bench:"


def outcomes(trials: pd.DataFrame, name: str) -> pd.DataFrame | None:
    """The latest finished evaluation of `push-bench:NAME`, indexed by (scene, trial)."""
    t = trials[(trials["method"] == PREFIX + name) & trials["finished"].astype(bool)]
    if t.empty:
        return None
    t = t[t["evaluation_id"] == t["evaluation_id"].max()]
    return t.set_index(["scenario_id", "trial"])


def seeds_of(trials: pd.DataFrame, arm: str, suffix: str = "") -> list[int]:
    pattern = re.compile(re.escape(PREFIX + arm) + r"-s(\d+)" + re.escape(suffix) + "$")
    return sorted({int(m.group(1)) for m in map(pattern.match, trials["method"].unique()) if m})


def classify(arm: pd.DataFrame, start: pd.DataFrame, expert: pd.DataFrame,
             teacher: pd.DataFrame | None, level: str) -> dict:
    keys = [k for k in arm.index if level == "all" or arm.loc[k, "level"] == level]
    out = collections.Counter()
    reasons: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for k in keys:
        a, s, e = (int(x.loc[k, "success"]) for x in (arm, start, expert))
        out["trials"] += 1
        out["arm harvests"] += a
        out["start harvests"] += s
        out["expert harvests"] += e
        if not s:
            out["start fails: teacher's reach" if not e else "start fails: imitation"] += 1
        if a:
            continue
        cls = ("teacher's reach" if not e else "the start's data" if not s
               else "the fine-tuning")
        out[f"arm fails: {cls}"] += 1
        reasons[cls][str(arm.loc[k, "failure_reason"])] += 1
        if cls == "teacher's reach" and teacher is not None and k in teacher.index:
            out["… of which the privileged teacher harvests"] += int(teacher.loc[k, "success"])
    return {"counts": out, "reasons": reasons}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default="sqlite:///runs/push_bench.db")
    ap.add_argument("--arm", default="ibrl-chain")
    ap.add_argument("--suffix", default="", help="after the seed: -actor (IBRL's RL actor alone)")
    ap.add_argument("--start", default="dagger-chain-scripted")
    ap.add_argument("--expert", default="expert-chain-s0")
    ap.add_argument("--teacher", default="teacher-chain-s0")
    ap.add_argument("--level", default="dense")
    ap.add_argument("--out", default="reports/dense_diagnosis.md")
    args = ap.parse_args()
    trials = Store(args.db).trials_frame()
    expert = outcomes(trials, args.expert)
    if expert is None:
        raise SystemExit(f"no finished {PREFIX}{args.expert} evaluation in {args.db}")
    teacher = outcomes(trials, args.teacher)
    rows, pooled, pooled_reasons = [], collections.Counter(), collections.defaultdict(
        collections.Counter)
    for seed in seeds_of(trials, args.arm, args.suffix):
        arm, start = outcomes(trials, f"{args.arm}-s{seed}{args.suffix}"), outcomes(
            trials, f"{args.start}-s{seed}")
        if arm is None or start is None:
            continue
        c = classify(arm, start, expert, teacher, args.level)
        rows.append((f"seed {seed}", c["counts"]))
        pooled.update(c["counts"])
        for k, v in c["reasons"].items():
            pooled_reasons[k].update(v)
    if not rows:
        raise SystemExit(f"no seed with both {args.arm} and {args.start} evaluated")
    rows.append(("pooled", pooled))
    cols = ["trials", "expert harvests", "start harvests", "arm harvests",
            "start fails: teacher's reach", "start fails: imitation",
            "arm fails: teacher's reach", "… of which the privileged teacher harvests",
            "arm fails: the start's data", "arm fails: the fine-tuning"]
    lines = [f"# Where `{args.arm}{args.suffix}` fails at {args.level}, trial by trial", "",
             f"Val trials of `{args.arm}` against its start `{args.start}` (same seed) and the "
             f"expert `{args.expert}`{'' if teacher is None else f', the privileged teacher `{args.teacher}`'}"
             f" (`{args.db}`). Each failure is in one class: the expert fails it too "
             "(teacher's reach), the expert harvests but the start does not (the start's "
             "data), the start harvests and the arm does not (the fine-tuning).", "",
             "| | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    lines += [f"| {name} | " + " | ".join(str(c.get(k, 0)) for k in cols) + " |"
              for name, c in rows]
    lines += ["", "Failure reasons of the arm's failures, pooled: " + "; ".join(
        f"{cls}: " + ", ".join(f"{r} {n}" for r, n in v.most_common())
        for cls, v in pooled_reasons.items()) if pooled_reasons else ""]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
