"""The curve to the paper's budget (issue 32): `vgpa`'s success against log env steps, fitted
with an interval and projected to the paper's 30,000 episodes.

Reads the committed record (`--db`, default `sqlite:///results/vgpa-results.db`), nothing
else: for each run of `--method` (the 1x and the 4x `vgpa` runs), the per-epoch validation
rows (`epochs`: the harvest of the greedy hierarchy on the validation scenes, and the push's
sub-goal rate on them, `extra.val_stage_rate[0]`) against the run's cumulative env steps.

The fit: success = a + b · log10(env steps), least squares on the epochs after `--skip`
(the warm-up, where the schedule still changes fast). Epochs are autocorrelated (one
epoch's networks are the next one's start), so the interval is a moving-block bootstrap
over epochs (blocks of `--block` epochs, 2,000 resamples, seeded): the 95 % interval of the
projected value. The projection is to the env steps 30,000 episodes would take at the run's
last 100 epochs' steps per episode — an extrapolation in log steps, valid only if the curve
keeps its shape; a logistic ceiling would bend it down, so it is an optimistic reading.

The held-out figures (test × 3, from the record's evaluations of each run) are printed beside
the fit as points, and the two-point line through the 1x and 4x test harvests is projected
the same way (no interval: two points).

    python benchmarks/projection.py                       # reports/projection.md + .png
    python benchmarks/projection.py --method vgpa --skip 20 --block 10
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

import vgpa_cli  # noqa: F401
from vgpa_cli.db.store import Store
from vgpa_cli.reports.table1 import select_trials
from vgpa_cli.suites import HELD_OUT

PAPER_EPISODES = 30_000
PAPER_SUCCESS = 0.967
"""The paper's 300 epochs × 100 episodes, and its reported VGPA success (Table I)."""


def fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(a, b) of y = a + b·x by least squares."""
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b)


def block_bootstrap(x: np.ndarray, y: np.ndarray, at: float, block: int,
                    n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """The 95 % interval of a + b·at under a moving-block bootstrap of the (x, y) pairs."""
    rng = np.random.default_rng(seed)
    m = len(x)
    starts = np.arange(max(1, m - block + 1))
    k = math.ceil(m / block)
    out = np.empty(n)
    for i in range(n):
        idx = np.concatenate([np.arange(s, min(m, s + block))
                              for s in rng.choice(starts, size=k)])[:m]
        a, b = fit(x[idx], y[idx])
        out[i] = a + b * at
    lo, hi = np.percentile(out, [2.5, 97.5])
    return float(lo), float(hi)


def run_curve(store: Store, run_id: int) -> pd.DataFrame:
    e = store.epochs_frame([run_id]).sort_values("epoch").reset_index(drop=True)
    push = [json.loads(x or "{}").get("val_stage_rate", [np.nan])[0] for x in e["extra"]]
    return pd.DataFrame({"epoch": e["epoch"], "episodes": e["episodes_total"],
                         "steps": e["env_steps_total"], "harvest": e["high_success"],
                         "push": pd.to_numeric(pd.Series(push), errors="coerce")})


def paper_steps(c: pd.DataFrame) -> float:
    """The env steps a run would have taken at 30,000 episodes, at its last 100 epochs'
    steps per episode."""
    tail = c[c["epoch"] > c["epoch"].max() - 100]
    per_episode = (tail["steps"].iloc[-1] - tail["steps"].iloc[0]) / max(
        1, tail["episodes"].iloc[-1] - tail["episodes"].iloc[0])
    return float(c["steps"].iloc[-1] + (PAPER_EPISODES - c["episodes"].iloc[-1]) * per_episode)


def test_harvest(trials: pd.DataFrame, run_id: int, perception: str) -> float | None:
    t = trials[(trials["run_id"] == run_id) & (trials["split"] == HELD_OUT)
               & (trials["perception"] == perception) & (trials["shift"].fillna("") == "")]
    return float(t["success"].mean()) if len(t) else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default="sqlite:///results/vgpa-results.db")
    ap.add_argument("--method", default="vgpa")
    ap.add_argument("--skip", type=int, default=20, help="warm-up epochs left out of the fit")
    ap.add_argument("--block", type=int, default=10, help="bootstrap block (epochs)")
    ap.add_argument("--out", default="reports")
    args = ap.parse_args()
    store = Store(args.db)
    runs = [r for r in store.list_runs() if r.method == args.method and r.status == "FINISHED"]
    if not runs:
        raise SystemExit(f"no finished {args.method} run in {args.db}")
    trials = select_trials(store.trials_frame())
    lines = [f"# `{args.method}`: success against env steps, projected to the paper's "
             f"{PAPER_EPISODES:,} episodes", "",
             f"Record: `{args.db}`. Fit: success = a + b·log10(env steps) over epochs > "
             f"{args.skip}; 95 % interval: moving-block bootstrap ({args.block}-epoch blocks, "
             "2,000 resamples). Per-epoch figures are the greedy hierarchy on the run's "
             "validation scenes (harvest) and the push's sub-goal rate on them. An "
             "extrapolation in log steps: optimistic if the curve bends towards a ceiling.", "",
             "| run | episodes | env steps | test harvest state / camera | metric | b per "
             "decade | at its end (fit) | steps at 30k episodes | projected | 95 % interval |",
             "|---|---:|---:|---|---|---:|---:|---:|---:|---|"]
    points = []
    curves = {}
    for r in sorted(runs, key=lambda r: r.episodes_done):
        c = run_curve(store, r.id)
        curves[r.name] = c
        target = paper_steps(c)
        state, camera = test_harvest(trials, r.id, "state"), test_harvest(trials, r.id, "camera")
        if state is not None:
            points.append((c["steps"].iloc[-1], state))
        use = c[c["epoch"] > args.skip]
        for metric in ("harvest", "push"):
            u = use.dropna(subset=[metric])
            if len(u) < 2 * args.block:
                lines.append(f"| {r.name} | {r.episodes_done:,} | {r.env_steps:,} | – | "
                             f"{metric} | fewer than {2 * args.block} epochs after "
                             f"{args.skip}: no fit | | | | |")
                continue
            x, y = np.log10(u["steps"].to_numpy(float)), u[metric].to_numpy(float)
            a, b = fit(x, y)
            lo, hi = block_bootstrap(x, y, math.log10(target), args.block)
            end = a + b * x[-1]
            proj = a + b * math.log10(target)
            tests = " / ".join("–" if v is None else f"{100 * v:.1f}" for v in (state, camera))
            lines.append(f"| {r.name} | {r.episodes_done:,} | {r.env_steps:,} | {tests} | "
                         f"{metric} | {100 * b:+.1f} | {100 * end:.1f} | {target:,.0f} | "
                         f"{100 * proj:.1f} | [{100 * lo:.1f}, {100 * hi:.1f}] |")
    if len(points) >= 2:
        (s1, h1), (s2, h2) = points[0], points[-1]
        b = (h2 - h1) / (math.log10(s2) - math.log10(s1))
        target = paper_steps(curves[max(runs, key=lambda r: r.episodes_done).name])
        proj = h2 + b * (math.log10(target) - math.log10(s2))
        lines += ["", f"Test × 3 (state), the two-point line through the shortest and the "
                  f"longest run: {100 * b:+.1f} points per decade of env steps; at "
                  f"{target:,.0f} steps ({PAPER_EPISODES:,} episodes) it reads "
                  f"**{100 * proj:.1f} %**, against the paper's {100 * PAPER_SUCCESS:.1f} %."]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "projection.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
        for name, c in curves.items():
            for ax, metric in zip(axes, ("harvest", "push")):
                ax.plot(c["steps"], c[metric].rolling(10, min_periods=1).mean(), label=name)
        for s, h in points:
            axes[0].plot([s], [h], "k*", ms=10)
        for ax, title in zip(axes, ("harvest (val, 10-epoch mean; ★ test × 3)",
                                    "push sub-goal reached (val)")):
            ax.set_xscale("log")
            ax.set_xlabel("env steps")
            ax.set_title(title)
            ax.set_ylim(0, 1)
        axes[0].axhline(PAPER_SUCCESS, ls="--", c="grey", lw=1)
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "projection.png", dpi=110)
        print(f"wrote {out / 'projection.md'} and {out / 'projection.png'}")
    except ImportError:
        print(f"wrote {out / 'projection.md'} (no matplotlib: no figure)")


if __name__ == "__main__":
    main()
