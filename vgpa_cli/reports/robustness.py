"""The robustness table (issue 15): each method's success under each domain shift, and the drop
from its own unshifted row — the sim-to-sim gap (docs/design.md §6).

What a row is: Table I's row (`table1.level_summary`: method × perception × suite ×
detector × shift × world, the latest finished evaluation per key and run, several runs of a
method pooled) at level `all`, on one suite (by content: the held-out one by default) and
one perception (camera by default: the sensor shifts act on rendered frames only).

- success % over all 60 × 3 trials, with Table I's Wilson interval over trials and, for a
  trained method with several runs, the 95 % percentile bootstrap over the runs' own success
  rates (`aggregate.mean_ci`, as Table I);
- drop (points) = unshifted success − shifted success of the *same* method, detector,
  weights and world on the same suite, and for a trained method of the same runs (a shift
  evaluated on some seeds only is compared with those seeds' unshifted success): positive
  is a loss; "–" when the method has no unshifted row there. For trained methods also the
  bootstrap interval over seeds of each run's own drop (runs with both evaluations);
- the oracle is labelled privileged: its drop measures the world (a shifted scene is
  harder or easier to solve at all), not perception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from vgpa_cli.reports.aggregate import mean_ci
from vgpa_cli.reports.table1 import (
    HELD_OUT, interval_text, keyed, level_summary, method_label, pct, select_trials,
    suite_order,
)
from vgpa_cli.sim.shift import BUILT_IN

COLUMNS = ["suite", "suite_path", "method", "privileged", "perception", "detector", "weights",
           "world", "calibrate", "shift", "runs", "trials", "successes", "success_rate", "ci_low", "ci_high",
           "seed_ci_low", "seed_ci_high", "unshifted_rate", "drop_points", "drop_runs",
           "drop_seed_ci_low", "drop_seed_ci_high"]
ROW = ["method", "detector", "weights", "world", "calibrate"]
"""What a shifted row is compared by with its unshifted row (the suite and perception are
fixed for the table): a cup-calibrated row's drop is from its own unshifted row."""
NONE = "none"

NOTE = ("Success over every trial of the suite (all levels). Drop = the method's unshifted "
        "success − its success under the shift, in percentage points (positive: worse under "
        "the shift; – : no unshifted row of the same method, detector and world); for a "
        "trained method both over the runs evaluated under that shift (the `none` column "
        "pools every run, as Table I does). 95 % CI "
        "(trials): Wilson. 95 % CI (seeds): percentile bootstrap over the runs' own rates "
        "(trained methods with several runs). The privileged oracle sees the true state: its "
        "drop is what the shift does to the scene itself, not to perception.")


def choose_suite(trials: pd.DataFrame, perception: str = "camera") -> str | None:
    """The suite (content hash) the table is about when none is given: the first in Table
    I's order (the held-out split first) that has shifted trials of `perception`."""
    t = keyed(trials)
    shifted = t[(t["perception"] == perception) & (t["shift"] != "")
                & ~t["suite_key"].str.startswith("path:")]
    if shifted.empty:
        return None
    order = suite_order(shifted.drop_duplicates("suite_key"))
    held = [k for k in order if (shifted.loc[shifted.suite_key == k, "split"] == HELD_OUT).any()]
    return (held or order)[0]


def robustness_table(trials: pd.DataFrame, suite_hash: str | None = None,
                     perception: str = "camera") -> pd.DataFrame:
    """The table from a `Store.trials_frame()` (see the module docstring): one row per method
    × detector × weights × world × shift (`none` first, then the built-in shifts in their
    order, then others), on the suite of content `suite_hash` (default `choose_suite`)."""
    picked = select_trials(trials)
    if picked.empty:
        return pd.DataFrame(columns=COLUMNS)
    digest = suite_hash or choose_suite(picked, perception)
    t = picked[(picked["perception"] == perception) & (picked["suite_key"] == digest)]
    if t.empty:
        return pd.DataFrame(columns=COLUMNS)
    rows = level_summary(t)
    rows = rows[rows["level"] == "all"].copy()
    rows["shift"] = rows["shift"].replace("", NONE)
    base = rows[rows["shift"] == NONE].set_index(ROW)["success_rate"]
    out = []
    for r in rows.to_dict("records"):
        key = tuple(r[c] for c in ROW)
        unshifted = (_paired_unshifted(t, r, float(base.get(key, math.nan)))
                     if r["shift"] != NONE else math.nan)
        drop_runs, lo, hi = _seed_drop(t, r) if r["shift"] != NONE else (0, math.nan, math.nan)
        out.append({**{c: r[c] for c in COLUMNS if c in r},
                    "unshifted_rate": unshifted,
                    "drop_points": 100 * (unshifted - r["success_rate"]),
                    "drop_runs": drop_runs, "drop_seed_ci_low": lo, "drop_seed_ci_high": hi})
    table = pd.DataFrame(out, columns=COLUMNS)
    rank = {s: i for i, s in enumerate((NONE, *BUILT_IN))}
    table = table.assign(_s=[rank.get(s, len(rank)) for s in table["shift"]],
                         _c=table["calibrate"] != "none")  # the uncalibrated row first
    return (table.sort_values(["privileged", "method", "detector", "world", "_c", "calibrate",
                               "_s", "shift"], kind="stable")
            .drop(columns=["_s", "_c"]).reset_index(drop=True))


def _mine(t: pd.DataFrame, row: dict) -> pd.DataFrame:
    """The trials of `row`'s method, world, detector, weights and calibration (every
    shift)."""
    return t[(t["method"] == row["method"]) & (t["world"] == row["world"])
             & (t["detector"] == row["detector"]) & (t["weights"] == row["weights"])
             & (t["calibrate"] == row["calibrate"])]


def _paired_unshifted(t: pd.DataFrame, row: dict, pooled: float) -> float:
    """The unshifted success a shifted row's drop is taken from: for a trained method, over
    the same runs as the shifted row (a shift evaluated on seed 0 only is compared with seed
    0's unshifted success, not with every seed's pool); for a baseline, its unshifted row."""
    mine = _mine(t, row)
    runs = mine.loc[mine["shift"] == _raw(row["shift"]), "run_id"].dropna().unique()
    if len(runs) == 0:
        return pooled
    plain = mine[(mine["shift"] == "") & mine["run_id"].isin(runs)]
    if plain.empty or set(plain["run_id"].unique()) != set(runs):
        return math.nan  # some run of the shifted row has no unshifted evaluation
    return float(plain["success"].mean())


def _raw(shift: str) -> str:
    return "" if shift == NONE else shift


def _seed_drop(t: pd.DataFrame, row: dict) -> tuple[int, float, float]:
    """(runs, low, high): the bootstrap interval over the runs of a trained method of each
    run's own drop in points (its unshifted rate − its shifted rate); NaN for a baseline
    (no runs) or fewer than two runs with both evaluations."""
    mine = _mine(t, row)
    if mine["run_id"].isna().all():
        return 0, math.nan, math.nan
    rate = mine.groupby(["shift", "run_id"])["success"].mean()
    shifted, plain = rate.get(row["shift"]), rate.get("")
    if shifted is None or plain is None:
        return 0, math.nan, math.nan
    both = shifted.index.intersection(plain.index)
    drops = [100 * (plain[i] - shifted[i]) for i in both]
    if len(drops) < 2:
        return len(drops), math.nan, math.nan
    _, lo, hi = mean_ci(drops)
    return len(drops), lo, hi


# ---------------------------------------------------------------------------- rendering
def _points(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:+.1f}".replace("-", "−")


def _points_ci(lo: float, hi: float) -> str:
    return "–" if math.isnan(lo) else f"[{_points(lo)}, {_points(hi)}]"


def _label(r, calibration: bool = True, detector: bool = False) -> str:
    """The method as Table I shows it (its calibration only with `calibration`), with its
    world and weights where not the default, and its detector with `detector`."""
    extra = [x for x in ((f"{r.detector} detector" if detector and r.detector else ""),
                         (f"world {r.world}" if r.world != "default" else ""),
                         (f"weights {r.weights[:8]}" if r.weights else "")) if x]
    name = method_label(r if calibration else r._replace(calibrate=NONE))
    return name + (f" ({', '.join(extra)})" if extra else "")


def heading(table: pd.DataFrame) -> str:
    r = table.iloc[0]
    detectors = sorted({d for d in table["detector"] if d})
    det = f" ({', '.join(detectors)} detector)" if detectors else ""
    return f"Suite {r.suite_path or '?'} · content {r.suite} · {r.perception} perception{det}"


# ---------------------------------------------------------------------------- the pivot
PIVOT_ROW = ["method", "detector", "weights", "world"]
"""A row of the pivot: `ROW` without the calibration, which is a column of its own."""


@dataclass(frozen=True)
class Pivot:
    """The robustness rows as one table (issue 31): a row per method × detector × weights ×
    world that has shifted evaluations; a column per shift (`none`, the unshifted row,
    first) × camera calibration (`none` first). A cell is (success, drop in points from the
    row's own unshifted success with the same calibration), or None: not evaluated."""

    heading: str
    shifts: tuple[str, ...]
    calibrations: tuple[str, ...]
    rows: tuple[tuple[str, bool, dict[tuple[str, str], tuple[float, float]]], ...]
    """(label, privileged, cells by (shift, calibration))."""
    unshifted_only: tuple[str, ...]
    """The labels of the methods of the table with no shifted evaluation."""

    @property
    def columns(self) -> list[tuple[str, str]]:
        return [(s, c) for s in self.shifts for c in self.calibrations]


def pivot(table: pd.DataFrame) -> Pivot | None:
    """The `Pivot` of a `robustness_table`; None when it has no shifted row."""
    shifted = table[table["shift"] != NONE]
    if shifted.empty:
        return None
    shifts = shift_order(table)
    calibrations = sorted(set(shifted["calibrate"]), key=lambda c: (c != NONE, c))
    several = table["detector"].nunique() > 1  # then the detector tells two rows apart
    rows, alone = [], []
    for _, g in table.groupby(PIVOT_ROW, sort=False):
        first = next(g.itertuples())
        label = _label(first, calibration=False, detector=several)
        if (g["shift"] == NONE).all():
            alone += [_label(r, detector=several) for r in g.itertuples()]
            continue
        cells = {(r.shift, r.calibrate): (r.success_rate, r.drop_points)
                 for r in g.itertuples() if r.calibrate in calibrations}
        rows.append((label, bool(first.privileged), cells))
    return Pivot(heading(table), tuple(shifts), tuple(calibrations), tuple(rows), tuple(alone))


def shift_order(table: pd.DataFrame) -> list[str]:
    """The table's shifts: `none` first, then the built-in shifts in their order, then
    others as they come (one method's rows alone need not hold every shift)."""
    rank = {s: i for i, s in enumerate((NONE, *BUILT_IN))}
    return sorted(dict.fromkeys(table["shift"]), key=lambda s: rank.get(s, len(rank)))


def cell_text(cell: tuple[float, float] | None, shift: str) -> tuple[str, str]:
    """(success %, the drop in points in brackets: "" unshifted or not evaluated)."""
    if cell is None:
        return "", ""
    return pct(cell[0]), "" if shift == NONE else f"({_points(cell[1])})"


def shift_label(shift: str) -> str:
    return "no shift" if shift == NONE else shift


def calibration_label(calibrate: str, short: bool = False) -> str:
    """`no calibration`, `cup calibration` (`no cal.`, `cup cal.` when `short`)."""
    word = "cal." if short else "calibration"
    return f"no {word}" if calibrate == NONE else f"{calibrate} {word}"


PIVOT_NOTE = ("Success % under each shift, the drop (points) from the same method's "
              "unshifted success with the same calibration in brackets (positive: worse "
              "under the shift; – : no unshifted row to take it from); each shift has a "
              "column per camera calibration (cal.: the camera's self-calibration, "
              "`vgpa eval --calibrate`).")


def pivot_markdown(p: Pivot) -> str:
    """The pivot as one Markdown table: a column per shift × calibration."""
    two = len(p.calibrations) > 1
    head = [shift_label(s) + (f", {calibration_label(c, short=True)}" if two else "")
            for s, c in p.columns]
    lines = [PIVOT_NOTE, "", "| method | " + " | ".join(head) + " |",
             "|---|" + "|".join("---:" for _ in head) + "|"]
    for label, _, cells in p.rows:
        shown = [" ".join(x for x in cell_text(cells.get((s, c)), s) if x) for s, c in p.columns]
        lines.append(f"| {label} | " + " | ".join(shown) + " |")
    if p.unshifted_only:
        lines += ["", "Evaluated unshifted only (their rows are in Table I): "
                  + ", ".join(p.unshifted_only) + "."]
    return "\n".join(lines) + "\n"


def to_markdown(table: pd.DataFrame) -> str:
    """The pivot (`pivot`: method × shift × calibration) and the long table."""
    if table.empty:
        return "no shifted evaluations of this suite and perception in the database\n"
    p = pivot(table)
    lines = [f"## {heading(table)}", ""]
    if p is not None:
        lines.append(pivot_markdown(p))
    head = ["method", "shift", "runs", "trials", "success %", "95 % CI (trials)",
            "95 % CI (seeds)", "drop (points)", "drop 95 % CI (seeds)"]
    lines += ["| " + " | ".join(head) + " |",
              "|---|---|" + "|".join("---:" for _ in head[2:]) + "|"]
    several = table["detector"].nunique() > 1
    for r in table.itertuples():
        lines.append("| " + " | ".join([
            _label(r, detector=several), r.shift, str(r.runs or "–"), str(r.trials),
            pct(r.success_rate), interval_text(r.ci_low, r.ci_high),
            interval_text(r.seed_ci_low, r.seed_ci_high), _points(r.drop_points),
            _points_ci(r.drop_seed_ci_low, r.drop_seed_ci_high)]) + " |")
    return "\n".join(lines) + "\n"


def figure(table: pd.DataFrame, path: str | Path) -> Path:
    """Grouped bars: success % per shift (groups) and method (bars), with the seed interval
    for trained methods with several runs and the Wilson interval otherwise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    shifts = shift_order(table)
    groups = list(table.groupby(ROW, sort=False))
    width = 0.8 / max(1, len(groups))
    # wide enough for the bars, but capped: 8 shifts × 10 methods was 39 inches wide
    fig, ax = plt.subplots(figsize=(min(14.0, max(7.0, 0.45 * len(shifts) * max(1, len(groups)) + 3)),
                                    4.0))
    x = np.arange(len(shifts))
    for i, (_, g) in enumerate(groups):
        by = {r.shift: r for r in g.itertuples()}
        ys, lo, hi = [], [], []
        for s in shifts:
            r = by.get(s)
            if r is None:
                ys.append(np.nan), lo.append(0.0), hi.append(0.0)
                continue
            seeds = not math.isnan(r.seed_ci_low)
            a, b = (r.seed_ci_low, r.seed_ci_high) if seeds else (r.ci_low, r.ci_high)
            ys.append(100 * r.success_rate)
            lo.append(100 * (r.success_rate - a)), hi.append(100 * (b - r.success_rate))
        ax.bar(x + (i - (len(groups) - 1) / 2) * width, ys, width, yerr=[lo, hi], capsize=2,
               label=_label(next(g.itertuples())))
    ax.set_xticks(x, shifts, rotation=20)
    ax.set_ylim(0, 105)
    ax.set_ylabel("harvest success (%)")
    ax.set_title(heading(table) + "\nerror bars: 95 % CI over seeds (trained methods with "
                 "several runs), else over trials (Wilson)", fontsize=8)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def write_robustness(trials: pd.DataFrame, out: str | Path, suite_hash: str | None = None,
                     perception: str = "camera") -> tuple[pd.DataFrame, list[Path]]:
    """Write robustness.md, robustness.csv and robustness.png into `out` when there are
    shifted evaluations of the suite and perception; returns the table and the paths."""
    table = robustness_table(trials, suite_hash, perception)
    if table.empty or (table["shift"] == NONE).all():
        return table, []
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    paths = [d / "robustness.md", d / "robustness.csv", d / "robustness.png"]
    paths[0].write_text("# Robustness — harvest success under domain shifts\n\n" + NOTE
                        + "\n\n" + to_markdown(table), encoding="utf-8")
    table.to_csv(paths[1], index=False, float_format="%.6g")
    figure(table, paths[2])
    return table, paths
