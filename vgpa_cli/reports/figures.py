"""The paper's Fig. 2 (VGPA vs HAC) and Fig. 3 (ablations), and the comparison tables.

Each figure has two panels, high-level and low-level validation success against epoch: the
mean over seeds as a line, the 95 % bootstrap interval over seeds as a band
(`reports.aggregate`). Beside them: epochs to 90 % high-level success per method, and the
final success per method, both with intervals, as CSV and Markdown.

    paths = write_comparison(store.epochs_frame(), Path("reports"))
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from vgpa_cli.reports.aggregate import (  # noqa: E402
    curve_area, curves, epochs_to_threshold, final_success, intervals_overlap,
)

FIG2 = "fig2_vgpa_vs_hac.png"
FIG3 = "fig3_ablation.png"
FIG2_METHODS = ("vgpa", "hac")
FIG3_METHODS = ("vgpa", "no-vg", "no-paes")
LABELS = {"vgpa": "VGPA", "hac": "HAC", "no-vg": "NO-VG", "no-paes": "NO-PAES",
          "flat": "flat DDPG+HER"}
COLOURS = {"vgpa": "tab:red", "hac": "tab:blue", "no-vg": "tab:green", "no-paes": "tab:orange",
           "flat": "tab:purple"}
PANELS = (("high_success", "high level"), ("low_success", "low level"))
FINAL_EPOCHS = 10
"""'Final' success is each seed's mean over its last this-many epochs: one epoch's validation
is 12 scenes (a binomial SE of up to 0.14), too noisy to end a curve on."""
SMOOTH_EPOCHS = 5
"""The figures draw each seed's trailing mean over this many epochs (the CSVs keep the raw
epochs)."""


def plot_curves(curve: pd.DataFrame, methods: Sequence[str], path: Path, title: str) -> Path:
    """Success vs epoch, one panel per level; methods absent from `curve` are left out, and a
    panel with no data says so rather than drawing empty axes silently."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, (metric, name) in zip(axes, PANELS):
        drawn = 0
        for method in methods:
            c = curve[(curve["method"] == method) & (curve["metric"] == metric)]
            if c.empty:
                continue
            seeds = int(c["n"].max())
            ax.plot(c["epoch"], c["mean"], color=COLOURS.get(method), lw=1.8,
                    label=f"{LABELS.get(method, method)} (n={seeds})")
            ax.fill_between(c["epoch"], c["ci_low"], c["ci_high"], color=COLOURS.get(method),
                            alpha=0.2, lw=0)
            drawn += 1
        if not drawn:
            ax.text(0.5, 0.5, "no runs", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(f"{name} success")
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if drawn:
            ax.legend(loc="upper left", fontsize=8)
    axes[0].set_ylabel("validation success (mean, 95 % CI over seeds)")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _fmt(m: float, lo: float, hi: float, pct: bool) -> str:
    if pd.isna(m):
        return "—"
    if pct:
        return f"{100 * m:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
    return f"{m:.1f} [{lo:.1f}, {hi:.1f}]"


def epochs_to_90_markdown(table: pd.DataFrame) -> str:
    lines = ["| method | seeds reaching 90 % | epochs to 90 % (mean [95 % CI]) |",
             "|---|---|---|"]
    for r in table.itertuples():
        cell = _fmt(r.mean, r.ci_low, r.ci_high, pct=False)
        if r.reached < r.seeds:
            cell += f" (censored at {r.budget + 1} for seeds that never reached it)"
        if r.reached == 0:
            cell = f"never within {r.budget} epochs"
        lines.append(f"| {LABELS.get(r.method, r.method)} | {r.reached}/{r.seeds} | {cell} |")
    return "\n".join(lines) + "\n"


def final_markdown(table: pd.DataFrame) -> str:
    lines = [f"| method | seeds | final high-level success (last {FINAL_EPOCHS} epochs) | "
             "final low-level success |", "|---|---|---|---|"]
    for method, g in table.groupby("method", sort=True):
        cells = {r.metric: _fmt(r.mean, r.ci_low, r.ci_high, pct=True) for r in g.itertuples()}
        lines.append(f"| {LABELS.get(method, method)} | {int(g['seeds'].max())} | "
                     f"{cells.get('high_success', '—')} | {cells.get('low_success', '—')} |")
    return "\n".join(lines) + "\n"


def area_markdown(table: pd.DataFrame) -> str:
    lines = ["| method | seeds | mean high-level validation success over all epochs |",
             "|---|---|---|"]
    for r in table[table["metric"] == "high_success"].itertuples():
        lines.append(f"| {LABELS.get(r.method, r.method)} | {r.seeds} | "
                     f"{_fmt(r.mean, r.ci_low, r.ci_high, pct=True)} |")
    return "\n".join(lines) + "\n"


def _verdict(better: tuple[float, float], worse: tuple[float, float]) -> str:
    """'holds' when the interval the claim says is better lies wholly above the other,
    'contradicted' when wholly below, 'undecided' when the 95 % intervals overlap."""
    if better[0] > worse[1]:
        return "holds"
    if better[1] < worse[0]:
        return "contradicted"
    return "undecided — the 95 % intervals overlap"


def _ci(row) -> str:
    return f"[{row['ci_low']:.1f}, {row['ci_high']:.1f}]"


def claims(final: pd.DataFrame, to90: pd.DataFrame,
           area: pd.DataFrame | None = None) -> list[str]:
    """The paper's comparisons, each as one sentence marked holds, contradicted or
    undecided by the 95 % seed intervals (non-overlapping intervals decide; overlapping
    ones do not). With `area` (`curve_area`), an ablation comparison also says how the two
    curves compare over the whole training."""
    out = []
    ar = (area[area["metric"] == "high_success"].set_index("method")
          if area is not None and not area.empty else None)
    hi = final[final["metric"] == "high_success"].set_index("method")
    if {"vgpa", "hac"} <= set(hi.index):
        v, h = hi.loc["vgpa"], hi.loc["hac"]
        verdict = _verdict((v["ci_low"], v["ci_high"]), (h["ci_low"], h["ci_high"]))
        out.append(f"VGPA final high-level success {100 * v['mean']:.1f} % "
                   f"[{100 * v['ci_low']:.1f}, {100 * v['ci_high']:.1f}] vs HAC "
                   f"{100 * h['mean']:.1f} % [{100 * h['ci_low']:.1f}, {100 * h['ci_high']:.1f}]"
                   f": {verdict} (claim: VGPA above; paper: 96.7 % vs 7.77 %).")
    t = to90.set_index("method") if not to90.empty else to90
    if "vgpa" in getattr(t, "index", []):
        v = t.loc["vgpa"]
        for abl in ("no-vg", "no-paes"):
            if abl not in t.index:
                continue
            a = t.loc[abl]
            head = (f"{LABELS[abl]} needs {a['mean']:.1f} epochs {_ci(a)} to 90 % "
                    f"({int(a['reached'])}/{int(a['seeds'])} seeds) vs VGPA {v['mean']:.1f} "
                    f"{_ci(v)} ({int(v['reached'])}/{int(v['seeds'])}): ")
            if v["reached"] == 0 and a["reached"] == 0:  # both censored: nothing to compare
                verdict = f"undecided — neither reached 90 % within {int(v['budget'])} epochs"
            else:  # more epochs is slower: the ablation's interval is the 'better' one
                verdict = _verdict((a["ci_low"], a["ci_high"]), (v["ci_low"], v["ci_high"]))
            if ar is not None and {"vgpa", abl} <= set(ar.index):
                va, aa = ar.loc["vgpa"], ar.loc[abl]
                apart = not intervals_overlap((va["ci_low"], va["ci_high"]),
                                              (aa["ci_low"], aa["ci_high"]))
                word = ("below VGPA" if aa["mean"] < va["mean"] else "above VGPA") \
                    if apart else "not distinguishable from VGPA"
                verdict += (f"; over the whole training its mean validation success is "
                            f"{100 * aa['mean']:.1f} % vs VGPA {100 * va['mean']:.1f} %, "
                            f"{word} at 95 %")
            out.append(head + verdict + " (claim: ablations slower).")
    return out


PAPER_DIRECT = {"slight": 0.757, "moderate": 0.583, "dense": 0.450}
"""Direct picking in the paper's Table I (simulation), by level."""
PAPER_VGPA = 0.967
"""VGPA in the paper's Table I (simulation)."""
HIERARCHIES = ("vgpa", "vgpa-demo", "vgpa-dagger", "vgpa-dagger-ft")
"""The methods whose held-out rows the Table I claims compare with direct picking: VGPA and
its named extensions, and their variants (`vgpa-dagger[pretrained]`, the shipped policy;
`vgpa[randomize all]`), each said as itself, never as VGPA."""


def table_claims(table: pd.DataFrame) -> list[str]:
    """The paper's Table I claims on the held-out suite's unshifted rows (`table1.table1`),
    through the camera where there is a camera row, else the state: occlusion costs direct
    picking (slight above dense), and VGPA — and each named extension — harvests more than
    direct picking. Each is marked by 95 % intervals as the training claims are: a trained
    method's over seeds when it has several runs, else Wilson's over trials."""
    from vgpa_cli.reports.headline import own_world
    from vgpa_cli.suites import HELD_OUT

    if table is None or table.empty:
        return []
    t = table[(table["split"] == HELD_OUT) & (table["shift"] == "")]
    out = []

    def row(method: str, level: str):
        """The method's row in its own world (`own_world`), camera first."""
        m = t[(t["method"] == method) & (t["level"] == level)
              & (t["world"] == own_world(method))]
        for perception in ("camera", "state"):
            r = m[m["perception"] == perception]
            if len(r):
                return r.iloc[0]
        return None

    def interval(r) -> tuple[float, float]:
        seeded = r["runs"] >= 2 and not pd.isna(r["seed_ci_low"])
        return ((r["seed_ci_low"], r["seed_ci_high"]) if seeded else (r["ci_low"], r["ci_high"]))

    def said(r) -> str:
        lo, hi = interval(r)
        return f"{100 * r['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"

    slight, dense = row("direct", "slight"), row("direct", "dense")
    if slight is not None and dense is not None:
        out.append(f"Occlusion costs direct picking ({slight['perception']}): slight "
                   f"{said(slight)} vs dense {said(dense)}: "
                   f"{_verdict(interval(slight), interval(dense))} (claim: dense below "
                   f"slight; paper: {100 * PAPER_DIRECT['slight']:.1f} % vs "
                   f"{100 * PAPER_DIRECT['dense']:.1f} %).")
    direct = row("direct", "all")
    hierarchies = sorted({m for m in t["method"] if m.split("[", 1)[0] in HIERARCHIES},
                         key=lambda m: (HIERARCHIES.index(m.split("[", 1)[0]), m))
    for method in hierarchies:
        mine = row(method, "all")
        if direct is None or mine is None:
            continue
        what = ("VGPA" if method == "vgpa" else f"{method} (VGPA's method, another regime)"
                if method.startswith("vgpa[") else f"{method} (a named extension of VGPA)")
        runs = f", {int(mine['runs'])} run(s)" if mine["runs"] else ""
        out.append(f"{what} harvests {said(mine)} of the held-out trials "
                   f"({mine['perception']}{runs}) vs direct picking "
                   f"{said(direct)}: {_verdict(interval(mine), interval(direct))} (claim: "
                   f"VGPA above direct picking; paper: {100 * PAPER_VGPA:.1f} % vs "
                   f"{100 * PAPER_DIRECT['slight']:.1f} / {100 * PAPER_DIRECT['moderate']:.1f}"
                   f" / {100 * PAPER_DIRECT['dense']:.1f} % by level).")
    return out


def write_comparison(epochs: pd.DataFrame, out_dir: Path,
                     table: pd.DataFrame | None = None) -> list[Path]:
    """Fig. 2, Fig. 3, the epochs-to-90 % and final-success tables into `out_dir`, and the
    paper's claims on them (and on Table I's `table`, if given)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    curve = curves(epochs)
    smoothed = curves(epochs, smooth=SMOOTH_EPOCHS)
    note = f" ({SMOOTH_EPOCHS}-epoch moving average per seed)"
    paths = [
        plot_curves(smoothed, FIG2_METHODS, out_dir / FIG2, "Fig. 2 — VGPA vs HAC" + note),
        plot_curves(smoothed, FIG3_METHODS, out_dir / FIG3,
                    "Fig. 3 — ablations of VG and PAES" + note),
    ]
    to90 = epochs_to_threshold(epochs)
    final = final_success(epochs, last=FINAL_EPOCHS)
    area = curve_area(epochs)
    curve.to_csv(out_dir / "comparison_curves.csv", index=False)
    to90.to_csv(out_dir / "epochs_to_90.csv", index=False)
    final.to_csv(out_dir / "final_success.csv", index=False)
    area.to_csv(out_dir / "curve_area.csv", index=False)
    md = out_dir / "comparison.md"
    found = claims(final, to90, area) + table_claims(table) or [
        "(not enough methods: the training claims need VGPA's runs beside HAC's or an "
        "ablation's, the Table I claims a held-out evaluation of direct picking)"]
    md.write_text("# Training comparison (validation success, mean and 95 % bootstrap CI over "
                  "seeds)\n\n## Final success\n\n" + final_markdown(final) +
                  "\n## Epochs to 90 % high-level success\n\n" + epochs_to_90_markdown(to90) +
                  "\n## Learning speed without a threshold\n\n" + area_markdown(area) +
                  "\n## Claims of the paper, checked on these runs and evaluations\n\n" +
                  "".join(f"- {c}\n" for c in found))
    return [*paths, out_dir / "comparison_curves.csv", out_dir / "epochs_to_90.csv",
            out_dir / "final_success.csv", out_dir / "curve_area.csv", md]
