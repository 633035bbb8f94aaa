"""Table I: success rate (with its 95 % interval) and mean harvest time per method × level.

Which trials count: the trials of *finished* evaluations (a killed eval keeps its trials in
the database but does not enter the table); for each method, perception and run the latest
such evaluation (a re-run of a baseline replaces its older result rather than doubling it).
Trials of several runs of one method (seeds) are pooled.

- success rate = successes / trials, with the Wilson score 95 % interval (exact enough at
  n = 60 and well-behaved at 0 % and 100 %, where the normal interval collapses);
- mean harvest time = mean of `harvest_time_s` over the *successful* trials (the paper's
  grasp time is measured on harvests), empty when there are none;
- for a trained method with several runs (seeds), also the 95 % percentile-bootstrap
  interval over the runs' own success rates (DESIGN §6: tables aggregate seeds with bootstrap
  intervals). The Wilson interval treats every trial as independent and so leaves out how
  much the result moves from seed to seed; the seed interval carries that. Every run meets
  the same trials, so the mean of the runs' rates is the pooled rate.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from vgpa_cli.scenarios.model import LEVELS

Z95 = 1.959963984540054
COLUMNS = ["method", "perception", "level", "trials", "successes", "success_rate", "ci_low",
           "ci_high", "runs", "seed_ci_low", "seed_ci_high", "mean_harvest_time_s"]


NOTE = ("Success pools every trial of a method's runs (seeds). 95 % CI (trials): Wilson, "
        "trials taken as independent. 95 % CI (seeds): percentile bootstrap over the runs' "
        "own success rates — the one to compare methods by, since it carries the seed-to-seed "
        "spread. Harvest time: successful trials only.")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion successes / n."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def select_trials(trials: pd.DataFrame) -> pd.DataFrame:
    """The trials that enter Table I (see the module docstring)."""
    if trials.empty:
        return trials
    done = trials[trials["finished"].astype(bool)]
    if done.empty:
        return done
    key = done["run_id"].fillna(-1).astype(int)
    latest = (done.assign(_run=key).groupby(["method", "perception", "_run"])["evaluation_id"]
              .transform("max"))
    return done[done["evaluation_id"] == latest]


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
    """Rows method × perception × level (slight, moderate, dense, then `all`)."""
    rows = []
    if trials.empty:
        return pd.DataFrame(rows, columns=COLUMNS)
    for (method, perception), g in trials.groupby(["method", "perception"], sort=False):
        for level in (*LEVELS, "all"):
            sub = g if level == "all" else g[g["level"] == level]
            n = int(len(sub))
            if n == 0:
                continue
            k = int(sub["success"].sum())
            lo, hi = wilson_interval(k, n)
            runs, s_lo, s_hi = seed_interval(sub)
            ok = sub[sub["success"] == 1]["harvest_time_s"]
            rows.append({"method": method, "perception": perception, "level": level,
                         "trials": n, "successes": k, "success_rate": k / n, "ci_low": lo,
                         "ci_high": hi, "runs": runs, "seed_ci_low": s_lo,
                         "seed_ci_high": s_hi,
                         "mean_harvest_time_s": float(ok.mean()) if len(ok) else float("nan")})
    out = pd.DataFrame(rows, columns=COLUMNS)
    return out.sort_values(["perception", "method"], kind="stable").reset_index(drop=True)


def table1(trials: pd.DataFrame) -> pd.DataFrame:
    """Table I from a `Store.trials_frame()`."""
    return level_summary(select_trials(trials))


def _pct(x: float) -> str:
    return "" if math.isnan(x) else f"{100 * x:.1f}"


def _ci(lo: float, hi: float) -> str:
    return "–" if math.isnan(lo) else f"[{_pct(lo)}, {_pct(hi)}]"


def _sec(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.2f}"


def to_markdown(t: pd.DataFrame) -> str:
    lines = ["| method | perception | level | runs | trials | success % | 95 % CI (trials) | "
             "95 % CI (seeds) | mean harvest time (s) |",
             "|---|---|---|---:|---:|---:|---|---|---:|"]
    for r in t.itertuples():
        lines.append(f"| {r.method} | {r.perception} | {r.level} | {r.runs or '–'} | "
                     f"{r.trials} | {_pct(r.success_rate)} | {_ci(r.ci_low, r.ci_high)} | "
                     f"{_ci(r.seed_ci_low, r.seed_ci_high)} | {_sec(r.mean_harvest_time_s)} |")
    return "\n".join(lines) + "\n"


def to_latex(t: pd.DataFrame) -> str:
    lines = [r"\begin{tabular}{l|l|l|r r r r}", r"\hline",
             r"\textbf{Method} & \textbf{Perception} & \textbf{Scene} & \textbf{Success (\%)} & "
             r"\textbf{95\,\% CI (trials)} & \textbf{95\,\% CI (seeds)} & "
             r"\textbf{Harvest time (s)} \\", r"\hline"]
    for (method, perception), g in t.groupby(["method", "perception"], sort=False):
        for i, r in enumerate(g.itertuples()):
            name = _tex(method) if i == 0 else ""
            per = perception if i == 0 else ""
            lines.append(f"{name} & {per} & {r.level} & {_pct(r.success_rate)} & "
                         f"{_ci(r.ci_low, r.ci_high)} & {_ci(r.seed_ci_low, r.seed_ci_high)} & "
                         f"{_sec(r.mean_harvest_time_s)} \\\\")
        lines.append(r"\hline")
    lines.append(r"\end{tabular}")
    return "\n".join(lines) + "\n"


def _tex(s: str) -> str:
    return s.replace("_", r"\_").replace("%", r"\%")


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
