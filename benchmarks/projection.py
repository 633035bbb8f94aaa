"""The curve to the paper's budget (issues 32, 37): `vgpa`'s success against log env steps,
fitted by a bounded curve with an interval and projected to the paper's 30,000 episodes.

Reads the committed record (`--db`, default `sqlite:///results/vgpa-results.db`), nothing
else: for each finished run of `--method` that has a test evaluation and is short of the
paper's budget (the 1x and the 4x `vgpa` runs), the per-epoch validation
rows (`epochs`: the harvest of the greedy hierarchy on the validation scenes, and the push's
sub-goal rate on them, `extra.val_stage_rate[0]`) against the run's cumulative env steps.

The fit (issue 37): a logistic in log env steps, success = 1 / (1 + exp(−(a + b·log10 steps))),
fitted by binomial (quasi-)likelihood on the epochs after each `--skip` window (the warm-up,
where the schedule still changes fast). A rate is a share, so its curve is bounded: the fit
and every bootstrap resample stay inside (0, 1), and no interval passes 100 % — the linear
fit this replaced (success = a + b·log10 steps) had an interval reaching 102.5 %. Epochs are
autocorrelated (one epoch's networks are the next one's start), so the interval is a
moving-block bootstrap over epochs (blocks of `--block` epochs, 2,000 resamples, seeded):
the 95 % interval of the projected value. The projection is to the env steps 30,000 episodes
would take at the run's last 100 epochs' steps per episode — an extrapolation in log steps,
valid only if the curve keeps its shape. Every run with enough epochs in a window is fitted,
the 1x beside the 4x; the slope is given as b (logit per decade) and in points per decade
at the run's end (b·p·(1 − p)).

The held-out figures (test × 3, from the record's evaluations of each run) are printed beside
the fit, and the two-point logistic through the 1x and 4x test harvests is projected the same
way (no interval: two points).

    python benchmarks/projection.py                       # reports/projection.md + .png
    python benchmarks/projection.py --method vgpa --skip 20,100,200,300 --block 10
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


def sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def fit(x: np.ndarray, y: np.ndarray, iterations: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of y = sigmoid(a + b·x) for each row of `x`, `y` ((n, m) or (m,)): binomial
    quasi-likelihood by Newton's method (logistic regression on shares), x centred per row for
    the steps and moved back after; a vanishing ridge keeps an all-zero row finite."""
    x, y = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(y, float))
    mean = x.mean(axis=1, keepdims=True)
    xc = x - mean
    a = np.log((y.mean(axis=1) + 1e-3) / (1 - y.mean(axis=1) + 1e-3))
    b = np.zeros(len(x))
    for _ in range(iterations):
        p = sigmoid(a[:, None] + b[:, None] * xc)
        w, r = p * (1 - p) + 1e-9, y - p
        g0, g1 = r.sum(axis=1), (r * xc).sum(axis=1)
        h00, h01, h11 = w.sum(axis=1), (w * xc).sum(axis=1), (w * xc * xc).sum(axis=1)
        det = h00 * h11 - h01 * h01
        da, db = (h11 * g0 - h01 * g1) / det, (h00 * g1 - h01 * g0) / det
        a, b = a + da, b + db
        if np.max(np.abs(da)) + np.max(np.abs(db)) < 1e-10:
            break
    return a - b * mean[:, 0], b


def block_bootstrap(x: np.ndarray, y: np.ndarray, at: float, block: int,
                    n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """The 95 % interval of sigmoid(a + b·at) under a moving-block bootstrap of the (x, y)
    pairs (every resample's fit at once)."""
    rng = np.random.default_rng(seed)
    m = len(x)
    starts = np.arange(max(1, m - block + 1))
    k = math.ceil(m / block)
    idx = np.stack([np.concatenate([np.arange(s, min(m, s + block))
                                    for s in rng.choice(starts, size=k)])[:m]
                    for _ in range(n)])
    a, b = fit(x[idx], y[idx])
    lo, hi = np.percentile(sigmoid(a + b * at), [2.5, 97.5])
    return float(lo), float(hi)


def logit(p: float) -> float:
    return math.log(p / (1 - p))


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


def fit_rows(name: str, c: pd.DataFrame, skip: int, block: int, tests: str,
             target: float) -> tuple[list[str], dict]:
    """The table rows of one run in one window, and its fitted harvest curve (for the
    figure), {} if the window leaves too few epochs."""
    use = c[c["epoch"] > skip]
    rows, curves = [], {}
    for metric in ("harvest", "push"):
        u = use.dropna(subset=[metric])
        if len(u) < 2 * block:
            rows.append(f"| {name} | > {skip} | {metric} | – | fewer than {2 * block} epochs "
                        f"after {skip}: no fit | | | | | |")
            continue
        x, y = np.log10(u["steps"].to_numpy(float)), u[metric].to_numpy(float)
        (a,), (b,) = fit(x, y)
        lo, hi = block_bootstrap(x, y, math.log10(target), block)
        end = float(sigmoid(a + b * x[-1]))
        proj = float(sigmoid(a + b * math.log10(target)))
        rows.append(f"| {name} | > {skip} | {metric} | {tests} | {b:+.2f} | "
                    f"{100 * b * end * (1 - end):+.1f} | {100 * end:.1f} | {target:,.0f} | "
                    f"{100 * proj:.1f} | [{100 * lo:.1f}, {100 * hi:.1f}] |")
        curves[metric] = (a, b, x[0])
    return rows, curves


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default="sqlite:///results/vgpa-results.db")
    ap.add_argument("--method", default="vgpa")
    ap.add_argument("--skip", default="20,100,200,300",
                    help="fit windows: the warm-up epochs left out of each fit, comma-separated")
    ap.add_argument("--block", type=int, default=10, help="bootstrap block (epochs)")
    ap.add_argument("--out", default="reports")
    args = ap.parse_args()
    skips = [int(v) for v in str(args.skip).split(",")]
    store = Store(args.db, create=False)
    trials = select_trials(store.trials_frame())
    # The curves projected are the runs the record reports on test (the 1x and 4x runs), short
    # of the paper's budget: a run evaluated on val only (a before/after check) is not one.
    runs = [r for r in store.list_runs() if r.method == args.method and r.status == "FINISHED"
            and r.episodes_done < PAPER_EPISODES and test_harvest(trials, r.id, "state") is not None]
    if not runs:
        raise SystemExit(f"no finished {args.method} run with a test report in {args.db}")
    lines = [f"# `{args.method}`: success against env steps, projected to the paper's "
             f"{PAPER_EPISODES:,} episodes", "",
             f"Record: `{args.db}`. Fit: success = 1 / (1 + exp(−(a + b·log10 env steps))), "
             "a logistic in log steps by binomial quasi-likelihood, over the epochs after each "
             f"window's warm-up; 95 % interval: moving-block bootstrap ({args.block}-epoch "
             "blocks, 2,000 resamples). Bounded: no fit and no interval leaves 0–100 %. "
             "Per-epoch figures are the greedy hierarchy on the run's validation scenes "
             "(harvest) and the push's sub-goal rate on them. b is in logit per decade of env "
             "steps; the slope at the end in points per decade.", "",
             "| run | fit window (epochs) | metric | test harvest state / camera | b | slope "
             "at its end | at its end (fit) | steps at 30k episodes | projected | 95 % "
             "interval |", "|---|---|---|---|---:|---:|---:|---:|---:|---|"]
    points, curves, fitted, points_measured = [], {}, {}, []
    ordered = sorted(runs, key=lambda r: r.episodes_done)
    for r in ordered:
        c = run_curve(store, r.id)
        curves[r.name] = c
        state, camera = test_harvest(trials, r.id, "state"), test_harvest(trials, r.id, "camera")
        if state is not None:
            points.append((c["steps"].iloc[-1], state))
    for skip in skips:
        for r in ordered:
            c = curves[r.name]
            tests = " / ".join("–" if v is None else f"{100 * v:.1f}" for v in (
                test_harvest(trials, r.id, "state"), test_harvest(trials, r.id, "camera")))
            rows, fits = fit_rows(r.name, c, skip, args.block, tests, paper_steps(c))
            lines += rows
            if "harvest" in fits and r.name not in fitted:  # the widest window's curve
                fitted[r.name] = fits["harvest"]
    if len(points) >= 2:
        (s1, h1), (s2, h2) = points[0], points[-1]
        b = (logit(h2) - logit(h1)) / (math.log10(s2) - math.log10(s1))
        target = paper_steps(curves[ordered[-1].name])
        proj = float(sigmoid(logit(h2) + b * (math.log10(target) - math.log10(s2))))
        lines += ["", f"Test × 3 (state), the two-point logistic through the shortest and the "
                  f"longest run ({100 * h1:.1f} % and {100 * h2:.1f} %): b = {b:+.2f} logit per "
                  f"decade of env steps; at {target:,.0f} steps ({PAPER_EPISODES:,} episodes) it "
                  f"reads **{100 * proj:.1f} %**, against the paper's {100 * PAPER_SUCCESS:.1f} %."]
    measured = [r for r in store.list_runs() if r.method == args.method
                and r.status == "FINISHED" and r.episodes_done >= PAPER_EPISODES
                and test_harvest(trials, r.id, "state") is not None]
    if measured:  # the paper's budget, trained: what the projection said against what it is
        lines += ["", f"Measured at the paper's budget ({PAPER_EPISODES:,} episodes), test × 3:",
                  "", "| run | seed | env steps | test harvest state | camera |",
                  "|---|---:|---:|---:|---:|"]
        for r in sorted(measured, key=lambda r: r.seed):
            state, camera = (test_harvest(trials, r.id, p) for p in ("state", "camera"))
            lines.append(f"| {r.name} | {r.seed} | {r.env_steps:,} | {100 * state:.1f} | "
                         f"{'–' if camera is None else f'{100 * camera:.1f}'} |")
            points_measured.append((r.env_steps, state))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "projection.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
        for i, (name, c) in enumerate(curves.items()):
            for ax, metric in zip(axes, ("harvest", "push")):
                ax.plot(c["steps"], c[metric].rolling(10, min_periods=1).mean(), label=name,
                        color=f"C{i}")
            if name in fitted:  # its logistic, from its first fitted epoch to 30k episodes
                a, b, x0 = fitted[name]
                xs = np.linspace(x0, math.log10(paper_steps(c)), 100)
                axes[0].plot(10 ** xs, sigmoid(a + b * xs), "--", color=f"C{i}", lw=1,
                             label=f"{name}: logistic, epochs > {skips[0]}")
        for s, h in points:
            axes[0].plot([s], [h], "k*", ms=10)
        for s, h in points_measured:  # trained at the paper's budget
            axes[0].plot([s], [h], "r*", ms=10)
        for ax, title in zip(axes, ("harvest (val, 10-epoch mean; ★ test × 3, red: paper budget; - - fit)",
                                    "push sub-goal reached (val)")):
            ax.set_xscale("log")
            ax.set_xlabel("env steps")
            ax.set_title(title)
            ax.set_ylim(0, 1)
        axes[0].axhline(PAPER_SUCCESS, ls="--", c="grey", lw=1)
        axes[0].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / "projection.png", dpi=110)
        print(f"wrote {out / 'projection.md'} and {out / 'projection.png'}")
    except ImportError:
        print(f"wrote {out / 'projection.md'} (no matplotlib: no figure)")


if __name__ == "__main__":
    main()
