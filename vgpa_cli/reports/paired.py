"""The shipped method against `vgpa-dagger` (or, when that ships, `vgpa-ibrl`) and the scripted
push, trial by trial (issues 31, 37).

    pairings = paired_comparisons(store.trials_frame(), store.list_runs())
    text = to_markdown(pairings)

The shipped method is what `vgpa_cli/data/pretrained/meta.json` names (its method and run).
On each held-out suite (by content), unshifted, its side is the shipped policy's own
evaluation (`<method>[pretrained]`) where there is one, else its run's (found by the run's
name: the record's ids are its own); against each counterpart's evaluation of the same suite
content, perception, detector, weights and camera calibration, each method in its own world
(`headline.own_world`), Table I's evaluation of each key (`table1.select_trials`). Trial k of
scene s is the same world and noise for both, so the pairs are (scene, trial), and
`evaluation.compare.compare_trials` gives, per level and over all, both rates, A − B with its
95 % interval, the discordant counts, McNemar's p and the verdict.

A counterpart with several runs (seeds) is compared seed by seed, one table per seed: the
shipped side is one policy, and pooling its one trial with each of several seeds would count
it several times. Where the database has no counterpart (or the two are not the same trials)
the comparison is a line saying so, never a table.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pandas as pd

from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.compare import Comparison, compare_trials, verdict_line
from vgpa_cli.reports.headline import own_world
from vgpa_cli.reports.table1 import (
    NO_CALIBRATION, by_suite, pct, select_trials, suite_heading, suite_order,
)
from vgpa_cli.suites import HELD_OUT

COUNTERPARTS = ("vgpa-dagger", "scripted-push")
"""What the shipped method is compared with: the imitation start it was fine-tuned from, and
the scripted baseline it has to beat. When the start itself ships (`vgpa-dagger`, the simpler
method the rule ships when fine-tuning is no better), its counterpart is the fine-tuned
method it was chosen over (`counterparts`)."""
ALTERNATIVE = {"vgpa-dagger": "vgpa-ibrl"}


def counterparts(method: str) -> tuple[str, ...]:
    """What `method`, shipped, is paired with: never itself."""
    return tuple(ALTERNATIVE.get(method, b) if b == method else b for b in COUNTERPARTS)
PAIRED_FILE = "paired.md"
PRETRAINED = "pretrained"
"""`<method>[pretrained]`: how the shipped policy's own evaluations are named
(`evaluation.protocol.pretrained_name`)."""
PROTOCOL = ["perception", "detector", "weights", "calibrate"]
"""What both sides of a pair must share besides the suite (and no shift)."""

NOTE = ("The shipped method (`vgpa_cli/data/pretrained/meta.json`) against each counterpart on "
        "the held-out suite, unshifted, trial by trial: a pair is one (scene, trial), the same "
        "world and noise for both, on the same suite content, perception, detector and "
        "camera calibration, each method in its own world. The shipped side is the shipped "
        "policy's own evaluation (`<method>[pretrained]`) where there is one, else its run's. "
        "A counterpart with several runs is compared seed by seed (a table per seed), not "
        "pooled. A − B in points with its 95 % interval (Newcombe's square-and-add, its counts "
        "divided by the design effect of scene clustering); A only / B only: the discordant "
        "trials; McNemar's exact p on them (trials taken as independent). A difference only "
        "where the interval excludes 0.")


@dataclass(frozen=True)
class Shipped:
    """The shipped method as meta.json names it."""

    method: str
    run: str | None
    """The run's name (its id is of the database it trained in)."""


@dataclass(frozen=True)
class Pairing:
    """One comparison of the shipped method with a counterpart, or why there is none."""

    suite: str
    """The suite's heading (`table1.suite_heading`)."""
    against: str
    """The counterpart's method."""
    protocol: str
    """`camera (color detector), cup calibration`; empty for a line about every protocol."""
    comparison: Comparison | None = None
    evaluations: tuple[int, int] | None = None
    source: str = ""
    """Which evaluation of the shipped method is side A."""
    scenes: int = 0
    trials_per_scene: int = 0
    note: str = ""
    """Why there is no comparison (when `comparison` is None)."""


def shipped_policy(path: Path | None = None) -> Shipped | None:
    """The method and run of the shipped policy's meta.json; None when there is none."""
    ref = path or resources.files("vgpa_cli").joinpath("data", PRETRAINED, "meta.json")
    try:
        meta = json.loads(ref.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return Shipped(str(meta["method"]), meta.get("run"))


def _protocol_text(key: dict) -> str:
    detector = f" ({key['detector']} detector" + (f", weights {key['weights'][:8]}"
                                                  if key["weights"] else "") + ")"
    calibrate = ("no calibration" if key["calibrate"] == NO_CALIBRATION
                 else f"{key['calibrate']} calibration")
    return f"{key['perception']}{detector if key['detector'] else ''}, {calibrate}"


def _protocols(t: pd.DataFrame) -> list[dict]:
    keys = t[PROTOCOL].drop_duplicates().to_dict("records")
    return sorted(keys, key=lambda k: (k["perception"] != "state", str(k["detector"]),
                                       str(k["weights"]), k["calibrate"] != NO_CALIBRATION,
                                       k["calibrate"]))


def _with(t: pd.DataFrame, key: dict) -> pd.DataFrame:
    return t[(t[PROTOCOL] == pd.Series(key)).all(axis=1)]


def paired_comparisons(trials: pd.DataFrame, runs, shipped: Shipped | None = None
                       ) -> list[Pairing]:
    """The `Pairing`s of the module doc from a `Store.trials_frame()` and `Store.list_runs()`
    (`shipped`: default meta.json's); [] when the database has no held-out suite."""
    shipped = shipped if shipped is not None else shipped_policy()
    t = select_trials(trials)
    if t.empty:
        return []
    t = t[(t["split"] == HELD_OUT) & (t["shift"] == "") & ~t["suite_key"].str.startswith("path:")]
    if t.empty or shipped is None:
        return []
    seeds = {r.id: r.seed for r in runs}
    run = next((r for r in runs if r.name == shipped.run), None)
    out = []
    for g in by_suite(t.assign(_rank=t["suite_key"].map(
            {k: i for i, k in enumerate(suite_order(t))})).sort_values("_rank", kind="stable")):
        heading = suite_heading(g)
        own = g[g["method"] == f"{shipped.method}[{PRETRAINED}]"]
        mine = g[(g["method"] == shipped.method) & (g["run_id"] == (run.id if run else -1))]
        if own.empty and mine.empty:
            who = f"{shipped.method}[{PRETRAINED}]" + (f" or run {shipped.run}" if shipped.run
                                                       else "")
            out += [Pairing(heading, b, "", note=f"no evaluation of the shipped method ({who}) "
                            "on this suite in the database: nothing to compare")
                    for b in counterparts(shipped.method)]
            continue
        for b in counterparts(shipped.method):
            theirs = g[(g["method"] == b) & (g["world"] == own_world(b))]
            if theirs.empty:
                where = ("in its own world " if (g["method"] == b).any() else "")
                out.append(Pairing(heading, b, "", note=f"no unshifted {b} evaluation of this "
                                   f"suite {where}in the database: nothing to pair the shipped "
                                   "method's trials with"))
                continue
            for key in _protocols(pd.concat([own, mine])):
                a, source = _with(own, key), "the shipped policy's own evaluation"
                if a.empty:
                    a, source = _with(mine, key), (f"its run's evaluation (no {shipped.method}"
                                                   f"[{PRETRAINED}] evaluation of this protocol)")
                out += _pair(heading, b, key, a, source, _with(theirs, key), seeds)
    return out


def _pair(heading: str, against: str, key: dict, a: pd.DataFrame, source: str,
          b: pd.DataFrame, seeds: dict[int, int]) -> list[Pairing]:
    """The shipped side `a` (one evaluation) against each run of `b` (or its one baseline
    evaluation), on protocol `key`."""
    protocol = _protocol_text(key)
    if b.empty:
        return [Pairing(heading, against, protocol, note=f"no {against} evaluation with this "
                        "perception, detector and calibration: nothing to pair")]
    a_label = _side_label(a, seeds)
    out = []
    run = b["run_id"].fillna(-1).astype(int)
    for r in sorted(set(run), key=lambda r: (seeds.get(r, r), r)):  # seed by seed
        theirs = b[run == r]
        b_label = _side_label(theirs, seeds)
        ids = (int(a["evaluation_id"].iloc[0]), int(theirs["evaluation_id"].iloc[0]))
        try:
            c = compare_trials(a, theirs, labels=(a_label, b_label))
        except VgpaError as e:
            out.append(Pairing(heading, against, protocol, evaluations=ids,
                               note=f"{a_label} and {b_label} cannot be paired: {e}"))
            continue
        out.append(Pairing(heading, against, protocol, c, ids, source,
                           scenes=int(a["scenario_id"].nunique()),
                           trials_per_scene=int(a.groupby("scenario_id").size().max())))
    return out


def _side_label(t: pd.DataFrame, seeds: dict[int, int]) -> str:
    """`vgpa-ibrl[pretrained]`, `scripted-push`, `vgpa-dagger run 7, seed 1`."""
    run = t["run_id"].iloc[0]
    method = str(t["method"].iloc[0])
    if run is None or (isinstance(run, float) and math.isnan(run)):
        return method
    seed = seeds.get(int(run))
    return f"{method} run {int(run)}" + (f", seed {seed}" if seed is not None else "")


# ---------------------------------------------------------------------------- rendering
def points(x: float) -> str:
    return f"{100 * x:+.1f}".replace("-", "−")


def rows(c: Comparison) -> list[list[str]]:
    """The cells of a comparison's table, a row per level and `all`: `HEAD`'s columns."""
    return [[r.level, str(r.trials), str(r.scenes), pct(r.success_a), pct(r.success_b),
             points(r.difference), f"[{points(r.low)}, {points(r.high)}]", str(r.a_wins),
             str(r.b_wins), f"{r.mcnemar_p:.3g}", f"{r.design_effect:.2f}", r.verdict]
            for r in c.rows]


HEAD = ["level", "trials", "scenes", "A %", "B %", "A − B (points)", "95 % CI", "A only",
        "B only", "McNemar p", "scene deff", "verdict"]


def title(p: Pairing) -> str:
    return f"against {p.against}" + (f" · {p.protocol}" if p.protocol else "")


def sides(p: Pairing) -> str:
    """`A = vgpa-ibrl[pretrained]: evaluation 18, the shipped policy's own evaluation; B = …:
    evaluation 17 — 60 scenes × 3 trials, paired by (scene, trial).`"""
    (la, lb), (ea, eb) = p.comparison.labels, p.evaluations
    return (f"A = {la}: evaluation {ea}, {p.source}; B = {lb}: evaluation {eb} — {p.scenes} "
            f"scenes × {p.trials_per_scene} trials, paired by (scene, trial).")


def to_markdown(pairings: list[Pairing]) -> str:
    """A heading per suite, per counterpart and protocol the comparison's table and verdict
    line, or the line saying why there is none."""
    if not pairings:
        return "No unshifted evaluation of a held-out suite in the database: nothing to pair.\n"
    lines: list[str] = []
    suite = None
    for p in pairings:
        if p.suite != suite:
            suite = p.suite
            lines += [f"## {suite}", ""]
        if p.comparison is None:
            lines += [f"- **{title(p)}**: {p.note}.", ""]
            continue
        lines += [f"### {title(p)}", "", sides(p), "",
                  "| " + " | ".join(HEAD) + " |",
                  "|---|" + "|".join("---:" for _ in HEAD[1:-1]) + "|---|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows(p.comparison)]
        lines += ["", f"**{verdict_line(p.comparison)}**", ""]
    return "\n".join(lines)


def write_paired(trials: pd.DataFrame, runs, out: Path) -> tuple[list[Pairing], Path]:
    """Write `PAIRED_FILE` into `out`; returns the pairings and its path."""
    pairings = paired_comparisons(trials, runs)
    path = Path(out) / PAIRED_FILE
    path.write_text("# Paired comparisons of the shipped method\n\n" + NOTE + "\n\n"
                    + to_markdown(pairings), encoding="utf-8")
    return pairings, path
