"""Across-seed aggregation of training curves: means with 95 % bootstrap confidence intervals.

The interval is the percentile bootstrap over seeds of `scipy.stats.bootstrap` — the same
estimator as rliable's stratified bootstrap when there is one task (ours: the harvest), which
is why rliable itself is not used (it pins `arch<8`, whose 7.x does not import under
pandas 3 here). Resampling is seeded, so a report is reproducible.

With three seeds the percentile interval is exactly [min, max] of the seeds: the chance that
all three resamples take the smallest value is 1/27 ≈ 3.7 % > 2.5 %. Hand-checked in the tests.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 9999
SEED = 0


def mean_ci(values: Sequence[float], confidence: float = CONFIDENCE,
            resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float, float]:
    """(mean, low, high) of `values` over seeds; NaNs are dropped. One value, or all equal,
    gives a zero-width interval (there is nothing to resample)."""
    x = np.asarray([v for v in values if v is not None and not _isnan(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if x.size == 1 or np.all(x == x[0]):
        return m, m, m
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate resamples of tiny samples
        res = stats.bootstrap((x,), np.mean, confidence_level=confidence,
                              n_resamples=resamples, method="percentile",
                              rng=np.random.default_rng(seed))
    ci = res.confidence_interval
    return m, float(ci.low), float(ci.high)


def curves(epochs: pd.DataFrame, metrics: Sequence[str] = ("high_success", "low_success"),
           smooth: int = 1) -> pd.DataFrame:
    """One row per (method, epoch, metric): n seeds, mean, ci_low, ci_high.

    `epochs` is `Store.epochs_frame()`; several runs of one method and seed (a rerun) keep the
    latest run only, so a seed is never counted twice. `smooth` > 1: each seed's curve is
    first its trailing moving average over that many epochs (fewer at the start).
    """
    cols = ["method", "epoch", "metric", "n", "mean", "ci_low", "ci_high"]
    if epochs.empty:
        return pd.DataFrame(columns=cols)
    df = latest_run_per_seed(epochs)
    if smooth > 1:
        df = df.sort_values(["run_id", "epoch"]).copy()
        for metric in metrics:
            df[metric] = (df.groupby("run_id")[metric]
                          .transform(lambda x: x.rolling(smooth, min_periods=1).mean()))
    rows = []
    for (method, epoch), g in df.groupby(["method", "epoch"], sort=True):
        for metric in metrics:
            vals = g[metric].dropna().tolist()
            m, lo, hi = mean_ci(vals)
            rows.append((method, int(epoch), metric, len(vals), m, lo, hi))
    return pd.DataFrame(rows, columns=cols)


def latest_run_per_seed(epochs: pd.DataFrame) -> pd.DataFrame:
    """Keep, for each (method, seed), the rows of its highest run id."""
    last = epochs.groupby(["method", "seed"])["run_id"].transform("max")
    return epochs[epochs["run_id"] == last]


def first_epoch_reaching(run_epochs: pd.DataFrame, metric: str, threshold: float
                         ) -> int | None:
    """The first epoch whose `metric` is ≥ threshold, or None if the run never got there."""
    hit = run_epochs[run_epochs[metric] >= threshold - 1e-12]
    return None if hit.empty else int(hit["epoch"].min())


def epochs_to_threshold(epochs: pd.DataFrame, metric: str = "high_success",
                        threshold: float = 0.9) -> pd.DataFrame:
    """Per method: seeds, how many reached `threshold`, and the epochs they needed.

    A seed that never reached it is censored at its budget + 1 (a lower bound on what it
    would have needed), so the mean and interval are over all seeds and a method that
    fails on some seeds is not flattered by dropping them; `reached` says how many did.
    """
    cols = ["method", "seeds", "reached", "mean", "ci_low", "ci_high", "budget"]
    if epochs.empty:
        return pd.DataFrame(columns=cols)
    df = latest_run_per_seed(epochs)
    rows = []
    for method, g in df.groupby("method", sort=True):
        needed, reached, budget = [], 0, 0
        for _, run in g.groupby("run_id"):
            last = int(run["epoch"].max())
            budget = max(budget, last)
            first = first_epoch_reaching(run, metric, threshold)
            reached += first is not None
            needed.append(first if first is not None else last + 1)
        m, lo, hi = mean_ci(needed)
        rows.append((method, len(needed), reached, m, lo, hi, budget))
    return pd.DataFrame(rows, columns=cols)


def final_success(epochs: pd.DataFrame, metrics: Sequence[str] = ("high_success",
                                                                  "low_success"),
                  last: int = 1) -> pd.DataFrame:
    """Per method and metric: the mean over each seed's last `last` epochs, then the mean and
    95 % interval over seeds."""
    cols = ["method", "metric", "seeds", "mean", "ci_low", "ci_high"]
    if epochs.empty:
        return pd.DataFrame(columns=cols)
    df = latest_run_per_seed(epochs)
    rows = []
    for method, g in df.groupby("method", sort=True):
        for metric in metrics:
            per_seed = [float(run.sort_values("epoch")[metric].tail(last).mean())
                        for _, run in g.groupby("run_id")]
            m, lo, hi = mean_ci(per_seed)
            rows.append((method, metric, len(per_seed), m, lo, hi))
    return pd.DataFrame(rows, columns=cols)


def curve_area(epochs: pd.DataFrame, metrics: Sequence[str] = ("high_success",)
               ) -> pd.DataFrame:
    """Learning speed without a threshold: per method and metric, each seed's mean validation
    success over all its epochs (the area under its curve, per epoch), then the mean and 95 %
    interval over seeds. It still ranks methods when none reaches 90 %."""
    return final_success(epochs, metrics, last=10 ** 9)


def intervals_overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Do the closed intervals a = (lo, hi) and b overlap?"""
    return not (a[1] < b[0] or b[1] < a[0])


def _isnan(v) -> bool:
    try:
        return math.isnan(float(v))
    except (TypeError, ValueError):
        return True
