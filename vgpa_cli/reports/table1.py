"""Table I: success rate (with its 95 % interval) and mean harvest time per method × level.

What a row is (docs/design.md §6): one method × perception × suite × detector (and weights) ×
shift × world × camera calibration. Rows of different suites, detectors, weights, shifts, worlds
or calibrations are never pooled:
- the suite is known by its content (`suite_hash`): a regenerated suite is a new suite, and an
  evaluation on the training suite never stands in for one on the held-out suite;
- a shifted evaluation never enters its method's unshifted row;
- the world is the `WorldConfig` the evaluation ran in (`default`, or a short hash), its
  perception switches apart: the camera's self-calibration (`evaluations.calibrate`,
  `perception.calibrate`) is a key of its own, named after the method when it is not
  `none` (`scripted-push [calibrate cup]`).
An evaluation written before schema 2 has no content hash: its suite is known only by its
folder (`unhashed`), and it never pools with hashed evaluations of the same folder.

Which trials count: the trials of *finished* evaluations (a killed eval keeps its trials in
the database but does not enter the table); per key and run, the latest such evaluation (a
re-run of a baseline replaces its older result rather than doubling it); per key and seed,
the latest run (a seed trained again, by a later pipeline, replaces its earlier run rather
than counting twice; the record keeps both). Trials of several runs of one method (seeds)
are pooled.

- success rate = successes / trials, with the Wilson score 95 % interval (exact enough at
  n = 60 and well-behaved at 0 % and 100 %, where the normal interval collapses);
- mean harvest time = mean of `harvest_time_s` over the *successful* trials (the paper's
  grasp time is measured on harvests), empty when there are none; a planner's search time is
  reported apart (`mean_search_time_s`), not in it;
- for a trained method with several runs (seeds), also the 95 % percentile-bootstrap
  interval over the runs' own success rates (docs/design.md §6: tables aggregate seeds with
  bootstrap intervals). The Wilson interval treats every trial as independent and so leaves out how
  much the result moves from seed to seed; the seed interval carries that. Every run meets
  the same trials, so the mean of the runs' rates is the pooled rate;
- a privileged method (the `oracle`) is labelled so (`privileged`, and "(privileged)" after
  its name): it sees what no robot can.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import pandas as pd

from vgpa_cli.config import PerceptionConfig, WorldConfig
from vgpa_cli.evaluation.compare import wilson_interval
from vgpa_cli.scenarios.model import LEVELS
from vgpa_cli.suites import HELD_OUT, short
from vgpa_cli.training.methods import is_privileged

KEY = ["suite_key", "method", "perception", "detector", "weights", "shift_key", "world",
       "calibrate"]
"""What one row of Table I is (with the level); rows of different keys are never pooled.
`shift_key` is the shift's name and the digest of its ranges (`evaluation.shifts`)."""
SHOWN_KEY = ["method", "perception", "detector", "weights", "shift", "world", "calibrate"]
"""The same within one suite, in the table's own columns (a shown shift name is unique per
`shift_key`)."""
COLUMNS = ["suite", "split", "suite_path", "method", "privileged", "perception", "detector",
           "weights", "shift", "world", "calibrate", "level", "trials", "successes", "success_rate",
           "ci_low", "ci_high", "runs", "seed_ci_low", "seed_ci_high", "mean_harvest_time_s",
           "mean_search_time_s"]
NO_CALIBRATION = "none"
"""`evaluations.calibrate` of an evaluation without self-calibration (and of every one
written before schema 4)."""
UNHASHED = "unhashed"
"""The `suite` of an evaluation written before schema 2 (its content was not recorded)."""

NOTE = ("One table per suite (by content; the held-out suite first) of its unshifted rows, "
        "then one per suite of its rows under domain shifts (robustness.md pivots those of "
        "one suite and perception: method × shift). A row is one method × perception × "
        "detector × shift × world × calibration; rows are never pooled across them. Success "
        "pools every trial of a method's runs (seeds). 95 % CI (trials): Wilson, trials taken "
        "as independent. 95 % CI (seeds): percentile bootstrap over the runs' own success "
        "rates — the one to compare methods by, since it carries the seed-to-seed spread. "
        "Harvest time: successful trials only. A privileged method sees the true state: it "
        "is the suite's ceiling, not a robot's result.")


# ---------------------------------------------------------------------------- the row key
def world_label(world_config) -> str:
    """`default` for the default world (and for a schema-1 evaluation, which ran in it),
    else the first 8 hex digits of the SHA-256 of the world's canonical JSON. The perception
    switches are not part of it (the calibration is a key of its own), and the hash is of
    the world without them, as before they existed, so a stored world keeps its label."""
    data = json.loads(world_config) if isinstance(world_config, str) else world_config
    try:
        world = WorldConfig.from_dict(data or {})
    except Exception:  # noqa: BLE001 - a world of other code: keep it apart, by its text
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:8]
    world = dataclasses.replace(world, perception=PerceptionConfig())
    if world == WorldConfig():
        return "default"
    # a world that differs only in the push's sub-goal is named by it (issue 20)
    base = WorldConfig()
    if world.task.push_goal != base.task.push_goal and dataclasses.replace(
            world, task=dataclasses.replace(world.task, push_goal=base.task.push_goal)) == base:
        return f"push_goal={world.task.push_goal}"
    fields = world.to_dict()
    del fields["perception"]
    text = json.dumps(fields, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def keyed(trials: pd.DataFrame) -> pd.DataFrame:
    """A trials frame with the columns of `KEY` (and `suite`, `split`, `suite_path`,
    `privileged`) filled; absent columns read as a schema-1 evaluation's. The folder shown
    for a suite is the one of its latest evaluation."""
    if "suite_key" in trials:
        return trials
    t = trials.copy()

    def col(name: str, default) -> pd.Series:
        if name not in t:
            return pd.Series([default] * len(t), index=t.index, dtype=object)
        return t[name].astype(object).where(t[name].notna(), default)

    digest = col("suite_hash", "")
    path = col("suite", "")
    t["suite_key"] = [h if h else f"path:{p}" for h, p in zip(digest, path)]
    t["suite"] = [short(h) if h else UNHASHED for h in digest]
    t["suite_path"] = t.assign(_p=path).groupby("suite_key")["_p"].transform("last")
    t["split"] = col("suite_split", "")
    t["detector"] = col("detector", "")
    t["weights"] = col("weights", "")
    t["shift"], t["shift_key"] = shift_columns(col("shift", ""), col("shift_params", None))
    worlds = col("world_config", "")
    labels = {w: world_label(w or None) for w in set(worlds)}
    t["world"] = [labels[w] for w in worlds]
    t["calibrate"] = col("calibrate", NO_CALIBRATION).replace("", NO_CALIBRATION)
    t["privileged"] = [is_privileged(m) for m in t["method"]]
    if "run_episodes" in t:
        seen: dict[str, str] = {}
        budgets = [seen.setdefault(f"{p}|{e}", budget_label(p, e))
                   for p, e in zip(t["run_preset"], t["run_episodes"])]
        t["method"] = [f"{m}[{b}]" if b else m for m, b in zip(t["method"], budgets)]
    return t


def budget_label(preset, episodes) -> str:
    """`4x budget` for a run whose config asked for 4 times its preset's episodes (issue
    32's `configs/vgpa-4x.toml`): such a run is its own row (`vgpa[4x budget]`), never pooled
    as a seed of the method at its preset's budget; `paper budget` for the paper's 30,000
    trials (`configs/vgpa-paper.toml`). Empty at the preset's own budget and where either
    is unknown."""
    from vgpa_cli.training.config import PRESETS, preset_config

    try:
        if preset not in PRESETS or episodes is None or math.isnan(float(episodes)):
            return ""
    except (TypeError, ValueError):
        return ""
    run = preset_config(preset).run
    ratio = float(episodes) / (run.epochs * run.episodes_per_epoch)
    if abs(ratio - 1.0) < 1e-9:
        return ""
    paper = preset_config("paper").run
    if float(episodes) == paper.epochs * paper.episodes_per_epoch:
        return "paper budget"  # the paper's 30,000 trials at another preset's settings
    return f"{ratio:g}x budget"


def shift_columns(names: pd.Series, params: pd.Series) -> tuple[list[str], list[str]]:
    """(shown name, key) of each trial's shift: the key is the name and the digest of the
    ranges it recorded, so one name with other ranges (a built-in changed by a later
    commit) is another row; such a name is shown with its digest (`stem@1a2b3c4d`)."""
    from vgpa_cli.evaluation.shifts import shift_digest

    digests = {p: shift_digest(p) for p in set(params) if p is not None}
    pairs = [(str(n), digests.get(p, "") if n else "") for n, p in zip(names, params)]
    seen: dict[str, set[str]] = {}
    for n, d in pairs:
        seen.setdefault(n, set()).add(d)
    shown = [f"{n}@{d}" if len(seen[n]) > 1 and d and "@" not in n else n for n, d in pairs]
    return shown, [f"{n}#{d}" if n else "" for n, d in pairs]


def select_trials(trials: pd.DataFrame) -> pd.DataFrame:
    """The trials that enter Table I (see the module docstring)."""
    if trials.empty:
        return keyed(trials)
    done = keyed(trials[trials["finished"].astype(bool)])
    if done.empty:
        return done
    run = done["run_id"].fillna(-1).astype(int)
    latest = done.assign(_run=run).groupby(KEY + ["_run"])["evaluation_id"].transform("max")
    done = done[done["evaluation_id"] == latest]
    if "run_seed" not in done:
        return done
    seeded = done["run_id"].notna() & done["run_seed"].notna()
    if not seeded.any():
        return done
    # a seed trained again (a later run of the method, the same seed) replaces its earlier run
    newest = done[seeded].groupby(KEY + ["run_seed"])["run_id"].transform("max")
    return done[~seeded | (done["run_id"] == newest.reindex(done.index))]


def select_suite(trials: pd.DataFrame, digest: str) -> pd.DataFrame:
    """Only the trials of the suite with content hash `digest` (`vgpa report --suite`)."""
    if "suite_hash" not in trials:
        return trials.iloc[0:0]
    return trials[trials["suite_hash"] == digest]


# ---------------------------------------------------------------------------- the table
def seed_interval(trials: pd.DataFrame) -> tuple[int, float, float]:
    """(runs, low, high): the bootstrap interval over the runs' success rates, NaN for a
    scripted baseline (no run) or a single run."""
    from vgpa_cli.reports.aggregate import mean_ci

    if "run_id" not in trials or trials["run_id"].isna().all():
        return 0, float("nan"), float("nan")
    rates = trials.groupby("run_id")["success"].mean()
    if len(rates) < 2:
        return len(rates), float("nan"), float("nan")
    _, lo, hi = mean_ci(rates.tolist())
    return len(rates), lo, hi


def level_summary(trials: pd.DataFrame) -> pd.DataFrame:
    """Rows key × level (slight, moderate, dense, then `all`): the unshifted rows first, then
    the shifted ones, each part by suite in report order (`suite_order`), within one by
    perception and method."""
    rows = []
    t = keyed(trials)
    for _, g in t.groupby(KEY, sort=False):
        first = g.iloc[-1]
        for level in (*LEVELS, "all"):
            sub = g if level == "all" else g[g["level"] == level]
            n = int(len(sub))
            if n == 0:
                continue
            k = int(sub["success"].sum())
            lo, hi = wilson_interval(k, n)
            runs, s_lo, s_hi = seed_interval(sub)
            ok = sub[sub["success"] == 1]["harvest_time_s"]
            search = sub["search_time_s"].dropna() if "search_time_s" in sub else ()
            rows.append({**{c: first[c] for c in ("suite", "split", "suite_path", "method",
                                                  "privileged", "perception", "detector",
                                                  "weights", "shift", "world", "calibrate",
                                                  "suite_key")},
                         "level": level, "trials": n, "successes": k, "success_rate": k / n,
                         "ci_low": lo, "ci_high": hi, "runs": runs, "seed_ci_low": s_lo,
                         "seed_ci_high": s_hi,
                         "mean_harvest_time_s": float(ok.mean()) if len(ok) else float("nan"),
                         "mean_search_time_s": (float(pd.Series(search).mean()) if len(search)
                                                else float("nan"))})
    out = pd.DataFrame(rows, columns=COLUMNS + ["suite_key"])
    if out.empty:
        return out[COLUMNS]
    rank = {key: i for i, key in enumerate(suite_order(out))}
    # the unshifted rows (the headline's) of every suite before any shifted row (issue 31)
    out = out.assign(_rank=out["suite_key"].map(rank), _shifted=out["shift"] != "").sort_values(
        ["_shifted", "_rank", "perception", "method"], kind="stable")
    return out[COLUMNS].reset_index(drop=True)


def suite_order(rows: pd.DataFrame) -> list[str]:
    """Suite keys in report order: the held-out suite(s) first, then the others by split and
    folder; unhashed (schema-1) suites after the hashed ones."""
    suites = rows.drop_duplicates("suite_key")
    return [r.suite_key for r in sorted(
        suites.itertuples(), key=lambda r: (r.suite == UNHASHED, r.split != HELD_OUT,
                                            str(r.split), str(r.suite_path)))]


def table1(trials: pd.DataFrame) -> pd.DataFrame:
    """Table I from a `Store.trials_frame()`."""
    return level_summary(select_trials(trials))


# ---------------------------------------------------------------------------- rendering
def pct(x: float) -> str:
    return "" if math.isnan(x) else f"{100 * x:.1f}"


def interval_text(lo: float, hi: float) -> str:
    return "–" if math.isnan(lo) else f"[{pct(lo)}, {pct(hi)}]"


def seconds_text(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.2f}"


def method_label(r) -> str:
    """The method, "(privileged)" for the oracle, and its camera calibration when it is not
    the default: `scripted-push [calibrate cup]`."""
    name = f"{r.method} (privileged)" if r.privileged else str(r.method)
    calibrate = getattr(r, "calibrate", NO_CALIBRATION) or NO_CALIBRATION
    return name if calibrate == NO_CALIBRATION else f"{name} [calibrate {calibrate}]"


def detector_label(r) -> str:
    if not r.detector:
        return "–"
    return f"{r.detector} ({r.weights[:8]})" if r.weights else str(r.detector)


def suite_heading(g: pd.DataFrame) -> str:
    """`Suite scenarios/test — held-out (test split) · content 1a2b3c4d5e6f`."""
    r = g.iloc[0]
    split = ("held-out (test split)" if r.split == HELD_OUT else
             f"{r.split} split" if r.split else "split not recorded")
    content = ("content not recorded (evaluated before schema 2)" if r.suite == UNHASHED
               else f"content {r.suite}")
    return f"Suite {r.suite_path or '?'} — {split} · {content}"


def by_suite(t: pd.DataFrame):
    """The table's rows one suite at a time, in the table's own (report) order."""
    keys = (t["suite"].astype(str) + "\0" + t["suite_path"].astype(str))
    for key in dict.fromkeys(keys):
        yield t[keys == key]


def extra_columns(g: pd.DataFrame) -> list[str]:
    """The key columns a suite's table shows besides method, perception and detector:
    shift and world, each only where the suite has rows of more than the unshifted,
    default world."""
    return [c for c, plain in (("shift", ""), ("world", "default")) if (g[c] != plain).any()]


def parts(t: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """Table I in the order it is shown (issue 31): (heading, rows) per suite of its
    unshifted rows — on the held-out suite, the headline's — then per suite of its shifted
    ones, which the robustness table pivots (method × shift)."""
    shifted = t["shift"].fillna("") != ""
    return ([(suite_heading(g), g) for g in by_suite(t[~shifted])]
            + [(f"{suite_heading(g)} — under domain shifts", g) for g in by_suite(t[shifted])])


def to_markdown(t: pd.DataFrame) -> str:
    """One heading and table per suite, its unshifted rows; then one per suite of its shifted
    rows (`parts`; shift and world columns: `extra_columns`)."""
    out = []
    for title, g in parts(t):
        extra = extra_columns(g)
        head = (["method", "perception", "detector"] + extra +
                ["level", "runs", "trials", "success %", "95 % CI (trials)", "95 % CI (seeds)",
                 "mean harvest time (s)"])
        lines = [f"## {title}", "", "| " + " | ".join(head) + " |",
                 "|" + "|".join("---:" if c in ("runs", "trials", "success %",
                                                "mean harvest time (s)") else "---"
                                for c in head) + "|"]
        for r in g.itertuples():
            cells = [method_label(r), r.perception, detector_label(r)]
            cells += [getattr(r, c) or "–" for c in extra]
            cells += [r.level, str(r.runs or "–"), str(r.trials), pct(r.success_rate),
                      interval_text(r.ci_low, r.ci_high),
                      interval_text(r.seed_ci_low, r.seed_ci_high),
                      seconds_text(r.mean_harvest_time_s)]
            lines.append("| " + " | ".join(cells) + " |")
        out.append("\n".join(lines) + "\n")
    return "\n".join(out)


def to_latex(t: pd.DataFrame) -> str:
    """One tabular per suite, headed by the suite."""
    parts = []
    for g in by_suite(t):
        lines = [f"% {suite_heading(g)}", r"\begin{tabular}{l|l|l|l|r r r r}", r"\hline",
                 r"\multicolumn{8}{l}{" + _tex(suite_heading(g)) + r"} \\", r"\hline",
                 r"\textbf{Method} & \textbf{Perception} & \textbf{Detector} & \textbf{Scene} & "
                 r"\textbf{Success (\%)} & \textbf{95\,\% CI (trials)} & "
                 r"\textbf{95\,\% CI (seeds)} & \textbf{Harvest time (s)} \\", r"\hline"]
        for _, rows in g.groupby(SHOWN_KEY, sort=False):
            for i, r in enumerate(rows.itertuples()):
                name = _tex(method_label(r)) if i == 0 else ""
                per = r.perception if i == 0 else ""
                det = _tex(detector_label(r)) if i == 0 else ""
                lines.append(f"{name} & {per} & {det} & {r.level} & {pct(r.success_rate)} & "
                             f"{interval_text(r.ci_low, r.ci_high)} & "
                             f"{interval_text(r.seed_ci_low, r.seed_ci_high)} & "
                             f"{seconds_text(r.mean_harvest_time_s)} \\\\")
            lines.append(r"\hline")
        lines.append(r"\end{tabular}")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def _tex(s: str) -> str:
    return s.replace("_", r"\_").replace("%", r"\%").replace("—", "---")


def write_table1(trials: pd.DataFrame, out: str | Path) -> tuple[pd.DataFrame, list[Path]]:
    """Write table1.md, table1.csv and table1.tex into `out`; returns the table and paths."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    t = table1(trials)
    paths = [d / "table1.md", d / "table1.csv", d / "table1.tex"]
    paths[0].write_text("# Table I — harvesting per occlusion level\n\n" + NOTE + "\n\n"
                        + to_markdown(t), encoding="utf-8")
    t.to_csv(paths[1], index=False, float_format="%.6g")
    paths[2].write_text(to_latex(t), encoding="utf-8")
    return t, paths
