"""Curve aggregation over seeds on a fixture database, and the Fig. 2 / Fig. 3 files."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from vgpa_cli.db.store import Store
from vgpa_cli.reports.aggregate import (
    curve_area, curves, epochs_to_threshold, final_success, intervals_overlap, mean_ci,
)
from vgpa_cli.reports.figures import FIG2, FIG3, claims, write_comparison

# high-level success per epoch, three seeds each (rows: seed; columns: epochs 1..3)
HIGH = {
    "vgpa": [[0.2, 0.9, 1.0], [0.5, 0.8, 0.9], [0.8, 0.95, 1.0]],
    "hac": [[0.0, 0.1, 0.1], [0.0, 0.0, 0.2], [0.1, 0.1, 0.0]],
    "no-vg": [[0.1, 0.5, 0.9], [0.0, 0.4, 0.8], [0.2, 0.6, 0.95]],
}


@pytest.fixture()
def store(tmp_path):
    st = Store(f"sqlite:///{tmp_path / 'fixture.db'}")
    for method, seeds in HIGH.items():
        for seed, values in enumerate(seeds):
            rid = st.create_run(f"{method}-s{seed}", method, "smoke", {}, seed, str(tmp_path))
            for epoch, v in enumerate(values, start=1):
                st.add_epoch(rid, epoch=epoch, high_success=v, low_success=min(1.0, v + 0.1))
    return st


def test_three_seed_percentile_interval_is_min_max():
    # P(all three resamples = the smallest) = 1/27 > 2.5 %: the bounds are the extremes
    m, lo, hi = mean_ci([0.2, 0.5, 0.8])
    assert (m, lo, hi) == pytest.approx((0.5, 0.2, 0.8))
    assert mean_ci([0.7]) == (0.7, 0.7, 0.7)
    assert mean_ci([0.4, 0.4, 0.4]) == pytest.approx((0.4, 0.4, 0.4))
    assert all(math.isnan(v) for v in mean_ci([]))


def test_many_seed_interval_is_near_the_normal_one():
    # 40 seeds of 0/1 with 20 successes: mean 0.5, CI ≈ 0.5 ± 1.96·√(0.25/40) = ±0.155
    m, lo, hi = mean_ci([0, 1] * 20)
    assert m == 0.5 and lo == pytest.approx(0.345, abs=0.03) and hi == pytest.approx(0.655,
                                                                                    abs=0.03)


def test_curves_on_fixture_db(store):
    c = curves(store.epochs_frame())
    row = c[(c.method == "vgpa") & (c.epoch == 1) & (c.metric == "high_success")].iloc[0]
    assert row.n == 3 and row["mean"] == pytest.approx(0.5)
    assert (row.ci_low, row.ci_high) == pytest.approx((0.2, 0.8))
    row = c[(c.method == "hac") & (c.epoch == 3) & (c.metric == "low_success")].iloc[0]
    # low = high + 0.1: (0.2, 0.3, 0.1) → mean 0.2, [0.1, 0.3]
    assert row["mean"] == pytest.approx(0.2) and (row.ci_low, row.ci_high) == pytest.approx(
        (0.1, 0.3))


def test_epochs_to_90_counts_and_censors(store):
    t = epochs_to_threshold(store.epochs_frame()).set_index("method")
    # vgpa: seeds reach 0.9 at epochs 2, 3, 2 → mean 7/3, CI [2, 3]
    assert t.loc["vgpa", "reached"] == 3
    assert t.loc["vgpa", "mean"] == pytest.approx(7 / 3)
    assert (t.loc["vgpa", "ci_low"], t.loc["vgpa", "ci_high"]) == pytest.approx((2, 3))
    # no-vg: 3, never (censored at 4), 3 → mean 10/3
    assert t.loc["no-vg", "reached"] == 2 and t.loc["no-vg", "mean"] == pytest.approx(10 / 3)
    # hac never: all censored at 4
    assert t.loc["hac", "reached"] == 0 and t.loc["hac", "mean"] == 4


def test_final_success_and_claims(store):
    epochs = store.epochs_frame()
    f = final_success(epochs)
    v = f[(f.method == "vgpa") & (f.metric == "high_success")].iloc[0]
    assert v["mean"] == pytest.approx((1.0 + 0.9 + 1.0) / 3)
    assert (v.ci_low, v.ci_high) == pytest.approx((0.9, 1.0))
    text = claims(f, epochs_to_threshold(epochs))
    assert ": holds" in text[0]  # vgpa [0.9, 1] vs hac [0, 0.2]: apart
    # no-vg [3, 4] epochs vs vgpa [2, 3]: they touch at 3, so nothing is decided
    assert "NO-VG" in text[1] and "undecided — the 95 % intervals overlap" in text[1]
    assert "[3.0, 4.0]" in text[1] and "[2.0, 3.0]" in text[1]


def test_claims_are_decided_by_the_seed_intervals_only():
    """Hand-made tables: apart above → holds, apart below → contradicted, overlap →
    undecided; for the ablations more epochs to 90 % is the claim."""
    def fin(rows):
        return pd.DataFrame([dict(method=m, metric="high_success", mean=mu, ci_low=lo,
                                  ci_high=hi) for m, mu, lo, hi in rows],
                            columns=["method", "metric", "mean", "ci_low", "ci_high"])

    def t90(rows):
        return pd.DataFrame([dict(method=m, seeds=3, reached=r, mean=mu, ci_low=lo, ci_high=hi,
                                  budget=100) for m, r, mu, lo, hi in rows])

    none = t90([])
    assert ": holds" in claims(fin([("vgpa", .6, .5, .7), ("hac", 0, 0, 0)]), none)[0]
    assert ": contradicted" in claims(fin([("vgpa", .1, 0, .2), ("hac", .5, .4, .6)]), none)[0]
    assert ": undecided" in claims(fin([("vgpa", .5, .4, .6), ("hac", .45, .3, .5)]), none)[0]
    to90 = t90([("vgpa", 3, 20, 15, 25), ("no-vg", 3, 40, 30, 50), ("no-paes", 3, 10, 5, 14)])
    text = claims(fin([]), to90)
    assert "NO-VG" in text[0] and ": holds" in text[0]
    assert "NO-PAES" in text[1] and ": contradicted" in text[1]
    both_censored = t90([("vgpa", 0, 101, 101, 101), ("no-vg", 0, 101, 101, 101)])
    assert "neither reached 90 %" in claims(fin([]), both_censored)[0]


def test_a_rerun_seed_counts_once(store, tmp_path):
    rid = store.create_run("vgpa-s0-again", "vgpa", "smoke", {}, 0, str(tmp_path))
    for epoch in (1, 2, 3):
        store.add_epoch(rid, epoch=epoch, high_success=0.0, low_success=0.0)
    c = curves(store.epochs_frame())
    row = c[(c.method == "vgpa") & (c.epoch == 1) & (c.metric == "high_success")].iloc[0]
    assert row.n == 3 and row["mean"] == pytest.approx((0.0 + 0.5 + 0.8) / 3)


def test_write_comparison_files(store, tmp_path):
    paths = write_comparison(store.epochs_frame(), tmp_path / "reports")
    names = {p.name for p in paths}
    assert {FIG2, FIG3, "epochs_to_90.csv", "comparison.md"} <= names
    for p in paths:
        assert p.exists() and p.stat().st_size > 0
    assert (tmp_path / "reports" / FIG2).read_bytes()[:4] == b"\x89PNG"
    md = (tmp_path / "reports" / "comparison.md").read_text()
    assert "| VGPA | 3/3 |" in md and "never within 3 epochs" in md


def test_empty_database_still_writes_figures(tmp_path):
    paths = write_comparison(pd.DataFrame(columns=["method", "seed", "run_id", "epoch",
                                                   "high_success", "low_success"]),
                             tmp_path)
    assert (tmp_path / FIG2).exists()
    assert intervals_overlap((0, 1), (1, 2)) and not intervals_overlap((0, 1), (1.1, 2))
    assert paths


def test_claims_are_undecided_when_nobody_reaches_90(tmp_path):
    st = Store(f"sqlite:///{tmp_path / 'zero.db'}")
    for method in ("vgpa", "no-paes"):
        for seed in range(3):
            rid = st.create_run(f"{method}-{seed}", method, "smoke", {}, seed, str(tmp_path))
            st.add_epoch(rid, epoch=1, high_success=0.0, low_success=0.0)
    epochs = st.epochs_frame()
    [text] = claims(final_success(epochs), epochs_to_threshold(epochs))
    assert "undecided" in text and "within 1 epochs" in text


def test_curve_area_is_the_per_seed_mean_over_epochs(store):
    a = curve_area(store.epochs_frame())
    v = a[a.method == "vgpa"].iloc[0]
    # per seed: (0.2+0.9+1.0)/3 = 0.7, (0.5+0.8+0.9)/3 = 0.7333, (0.8+0.95+1.0)/3 = 0.9167
    assert v["mean"] == pytest.approx((0.7 + 2.2 / 3 + 2.75 / 3) / 3)
    assert (v.ci_low, v.ci_high) == pytest.approx((0.7, 2.75 / 3))   # 3 seeds: [min, max]
    h = a[a.method == "hac"].iloc[0]
    assert h["mean"] == pytest.approx(0.2 / 3) and h.ci_low == h.ci_high  # all seeds equal


def test_undecided_ablation_claim_compares_the_whole_curves(tmp_path):
    """Nobody reaches 90 %: the claim stays undecided at 90 % and adds the curve areas —
    NO-PAES's [0.0, 0.1] lies below VGPA's [0.3, 0.5], so it reads 'below VGPA'."""
    st = Store(f"sqlite:///{tmp_path / 'area.db'}")
    for method, per_seed in (("vgpa", (0.3, 0.4, 0.5)), ("no-paes", (0.0, 0.05, 0.1))):
        for seed, v in enumerate(per_seed):
            rid = st.create_run(f"{method}-{seed}", method, "smoke", {}, seed, str(tmp_path))
            for epoch in (1, 2):
                st.add_epoch(rid, epoch=epoch, high_success=v, low_success=v)
    epochs = st.epochs_frame()
    [text] = claims(final_success(epochs), epochs_to_threshold(epochs), curve_area(epochs))
    assert "undecided" in text and "5.0 % vs VGPA 40.0 %" in text and "below VGPA" in text
    md = write_comparison(epochs, tmp_path / "r")[-1].read_text()
    assert "Learning speed" in md and "| NO-PAES | 3 | 5.0 % [0.0, 10.0] |" in md


def test_report_compares_finished_runs_only(tmp_path):
    """A run still training would end its seed's curve early (and censor epochs-to-90 at its
    last epoch): `vgpa report` leaves it out of the comparison."""
    from typer.testing import CliRunner

    from vgpa_cli.cli.app import app

    url = f"sqlite:///{tmp_path / 'mixed.db'}"
    st = Store(url)
    for seed, status in ((0, "FINISHED"), (1, "RUNNING")):
        rid = st.create_run(f"vgpa-{seed}", "vgpa", "smoke", {}, seed, str(tmp_path))
        for epoch in range(1, (4 if status == "FINISHED" else 2) + 1):
            st.add_epoch(rid, epoch=epoch, high_success=0.5, low_success=0.5)
        st.set_status(rid, status)
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(tmp_path / "r")])
    assert r.exit_code == 0, r.output
    md = (tmp_path / "r" / "comparison.md").read_text()
    assert "| VGPA | 0/1 | never within 4 epochs |" in md


def test_smoothed_curves_are_trailing_means_per_seed(store):
    c = curves(store.epochs_frame(), smooth=2)
    row = c[(c.method == "vgpa") & (c.epoch == 2) & (c.metric == "high_success")].iloc[0]
    # seeds at epoch 2: (0.2+0.9)/2, (0.5+0.8)/2, (0.8+0.95)/2
    assert row["mean"] == pytest.approx((0.55 + 0.65 + 0.875) / 3)
    first = c[(c.method == "vgpa") & (c.epoch == 1) & (c.metric == "high_success")].iloc[0]
    assert first["mean"] == pytest.approx((0.2 + 0.5 + 0.8) / 3)  # one epoch: itself
