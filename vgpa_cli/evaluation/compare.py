"""Paired comparison of two policies on the same scenes and trials (docs/design.md §6, issue 31).

Trial k of scene s is one world and one noise draw for every method (`protocol.trial_seed`),
so two evaluations on the same suite differ trial by trial, and the comparison is of pairs:
per level and over all levels, both success rates, the paired difference A − B with its 95 %
interval, the discordant counts (b: A harvests where B does not; c: the reverse), McNemar's
exact p, and a verdict. A difference is only called when its interval excludes 0.

The interval (`paired_interval`). Newcombe's square-and-add interval for paired proportions
(Newcombe 1998, "method 10"; the one Fagerland, Lydersen & Laake 2014 recommend), on counts
divided by the Rao–Scott design effect of scene clustering (Rao & Scott 1992):
- it is built from two Wilson intervals, so it keeps its coverage with few discordant pairs
  and at 0 % and 100 % (a level where both policies harvest every trial is common here),
  where a Wald interval or a bootstrap collapses to zero width — a bootstrap over scenes
  calls one discordant scene a difference with an interval [1, 1];
- the trials of one scene are not independent (one scene is hard for a policy on every trial
  seed), so counting them as independent pairs would overstate the evidence up to the number
  of trials per scene; the design effect (`design_effect`) is the between-scene variance of
  the difference over the variance were the trials independent (within levels), at least 1,
  and the counts are divided by it: three identical trials of a scene weigh as one;
- it needs no random numbers: a report is the same every time.
McNemar's exact test (`mcnemar_exact`) is reported beside it, as the brief of issue 31 asks,
on the raw discordant counts (it takes trials as independent); the verdict says whether it
agrees at 0.05.

Across seeds (`iqm`, `probability_of_improvement`; `compare_seeds` for two methods of several
runs each, what `vgpa compare A1,A2,… B1,B2,…` prints): rliable's aggregate IQM and probability
of improvement on (seeds × tasks) score matrices, with rliable's stratified-bootstrap percentile
interval (`stratified_bootstrap`). Only `rliable.metrics` is imported: `rliable.library`
imports `arch`, and rliable pins `arch<8`, whose 7.x does not import under pandas 3, while
arch 8 and later refuse the `random_state` keyword rliable passes it. Its bootstrap draws
every resample from numpy's *global* RNG (`np.random.choice`), whatever `random_state` says;
`stratified_bootstrap` makes the same draws, in the same order, from its own
`RandomState(seed)`, so it equals `rliable.library.get_interval_estimates` after
`np.random.seed(seed)`, and leaves the global RNG alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from rliable import metrics

from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.shifts import shift_digest
from vgpa_cli.scenarios.model import LEVELS
from vgpa_cli.suites import short

ALL = "all"
"""The row over every level."""
ALPHA = 0.05
A_BETTER, B_BETTER, NO_DIFFERENCE = "A better", "B better", "no difference"
KEY = ["scenario_id", "trial"]
"""What pairs a trial of A with one of B."""
REPS = 2000
"""Bootstrap resamples of the across-seed estimates (rliable's default is 50 000)."""
SEED = 0
"""The bootstrap's seed: a report is reproducible."""
Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile: two-sided 95 % intervals."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion successes / n."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


# ---------------------------------------------------------------------------- formulas
def mcnemar_exact(b: int, c: int) -> float:
    """McNemar's exact two-sided p of b discordant pairs one way and c the other:
    p = min(1, 2·P[X ≤ min(b, c)]), X ~ Bin(b + c, ½); 1 when b + c = 0.
    b = 0, c = 5: 2/32 = 0.0625; b = 2, c = 10: 2·(1 + 12 + 66)/4096 = 0.03857421875."""
    n, k = int(b) + int(c), min(int(b), int(c))
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)


def newcombe_interval(both: float, a_only: float, b_only: float, neither: float,
                      z: float = Z95) -> tuple[float, float]:
    """Newcombe's square-and-add interval for p_A − p_B from a paired 2×2 table (Newcombe
    1998, method 10): with the Wilson intervals (l_A, u_A), (l_B, u_B) of the two marginal
    rates p_A = (both + a_only)/n, p_B = (both + b_only)/n and φ their correlation,
        L = Δ − √((p_A − l_A)² + (u_B − p_B)² − 2φ(p_A − l_A)(u_B − p_B)),
        U = Δ + √((u_A − p_A)² + (p_B − l_B)² − 2φ(u_A − p_A)(p_B − l_B)),
    φ = (ad − bc − n/2)/√(efgh) when ad − bc > n/2, 0 when 0 ≤ ad − bc ≤ n/2, else
    (ad − bc)/√(efgh) (e…h the margins; 0 when one is empty). Counts may be fractional
    (Rao–Scott's). Cavo et al. 2012 (59, 6, 16, 80): −0.0621, [−0.1186, −0.0046]."""
    n = both + a_only + b_only + neither
    if n <= 0:
        return math.nan, math.nan
    pa, pb = (both + a_only) / n, (both + b_only) / n
    la, ua = wilson_interval(both + a_only, n, z)
    lb, ub = wilson_interval(both + b_only, n, z)
    margins = (both + a_only) * (b_only + neither) * (both + b_only) * (a_only + neither)
    cross = both * neither - a_only * b_only
    if margins <= 0 or 0 <= cross <= n / 2:
        phi = 0.0
    else:
        phi = (cross - n / 2 if cross > 0 else cross) / math.sqrt(margins)
    d = pa - pb
    low = d - math.sqrt(max(0.0, (pa - la) ** 2 + (ub - pb) ** 2
                            - 2 * phi * (pa - la) * (ub - pb)))
    high = d + math.sqrt(max(0.0, (ua - pa) ** 2 + (pb - lb) ** 2
                             - 2 * phi * (ua - pa) * (pb - lb)))
    return max(-1.0, low), min(1.0, high)


def design_effect(pairs: pd.DataFrame) -> float:
    """Rao–Scott design effect of the mean paired difference when trials cluster in scenes,
    within levels (strata). With d_i = A_i − B_i ∈ {−1, 0, 1}, n trials, S_s the sum of d
    over scene s's n_s trials and d̄_h the mean of level h:
        V_trial = Σ_h Σ_{i∈h} (d_i − d̄_h)² / n²   (were the trials independent),
        V_scene = Σ_h Σ_{s∈h} (S_s − n_s·d̄_h)² / n²   (between scenes),
    deff = max(1, V_scene / V_trial); 1 when V_trial = 0 (no discordant spread). A scene's
    k identical trials give deff = k exactly; independent-looking trials give ≈ 1."""
    d = pairs["a"].astype(float) - pairs["b"].astype(float)
    level_mean = d.groupby(pairs["level"]).transform("mean")
    v_trial = float(((d - level_mean) ** 2).sum())
    if v_trial <= 0:
        return 1.0
    g = pd.DataFrame({"level": pairs["level"], "scene": pairs["scenario_id"], "d": d,
                      "m": level_mean})
    scene = g.groupby(["level", "scene"]).agg(s=("d", "sum"), n=("d", "size"), m=("m", "first"))
    v_scene = float(((scene["s"] - scene["n"] * scene["m"]) ** 2).sum())
    return max(1.0, v_scene / v_trial)


def paired_interval(pairs: pd.DataFrame, z: float = Z95) -> tuple[float, float, float, float]:
    """(A − B, low, high, design effect) of paired outcomes (columns a, b ∈ {0, 1}, level,
    scenario_id): Newcombe's interval on the counts divided by the design effect."""
    a, b = pairs["a"] == 1, pairs["b"] == 1
    cells = [int((a & b).sum()), int((a & ~b).sum()), int((~a & b).sum()),
             int((~a & ~b).sum())]  # both, A only, B only, neither
    deff = design_effect(pairs)
    low, high = newcombe_interval(*(x / deff for x in cells), z=z)
    return (cells[1] - cells[2]) / len(pairs), low, high, deff


def verdict(low: float, high: float) -> str:
    """A difference only when the interval excludes 0."""
    if low > 0:
        return A_BETTER
    if high < 0:
        return B_BETTER
    return NO_DIFFERENCE


# ---------------------------------------------------------------------------- pairing
def pair_trials(a: pd.DataFrame, b: pd.DataFrame, labels: tuple[str, str] = ("A", "B")
                ) -> pd.DataFrame:
    """The trials of two evaluations (`Store.trials_frame([id])`) paired by (scenario_id,
    trial): columns scenario_id, trial, level, a, b. A one-line `VgpaError` when they are
    not on the same suite content, perception and domain shift, or not on the same keys."""
    la, lb = labels
    for frame, label in ((a, la), (b, lb)):
        if frame.empty:
            raise VgpaError(f"{label} has no trials")
        dup = frame[frame.duplicated(KEY)]
        if len(dup):
            r = dup.iloc[0]
            raise VgpaError(f"{label} has more than one trial {r.trial} of {r.scenario_id}: "
                            "compare one evaluation with one evaluation")
    _same_protocol(a, b, labels)
    keys_a, keys_b = set(zip(a.scenario_id, a.trial)), set(zip(b.scenario_id, b.trial))
    if keys_a != keys_b:
        only_a, only_b = sorted(keys_a - keys_b), sorted(keys_b - keys_a)
        first = (only_a or only_b)[0]
        raise VgpaError(f"{la} and {lb} are not on the same scenes and trials: "
                        f"{len(only_a)} (scene, trial) only in {la}, {len(only_b)} only in "
                        f"{lb} (e.g. {first[0]} trial {first[1]})")
    pairs = a[[*KEY, "level", "success"]].merge(
        b[[*KEY, "level", "success"]], on=KEY, suffixes=("_a", "_b"))
    bad = pairs[pairs.level_a != pairs.level_b]
    if len(bad):
        raise VgpaError(f"scene {bad.iloc[0].scenario_id} is {bad.iloc[0].level_a} in {la} "
                        f"but {bad.iloc[0].level_b} in {lb}")
    return (pairs.rename(columns={"level_a": "level", "success_a": "a", "success_b": "b"})
            .drop(columns="level_b").astype({"a": int, "b": int}))


def _same_protocol(a: pd.DataFrame, b: pd.DataFrame, labels: tuple[str, str]) -> None:
    """Suite content, perception and shift must be one (the columns both frames have)."""
    def one(frame: pd.DataFrame, col: str, label: str):
        values = [None if pd.isna(v) else v for v in frame[col].drop_duplicates()]
        if len(set(values)) != 1:
            raise VgpaError(f"{label} mixes {len(set(values))} values of {col}: compare one "
                            "evaluation with one evaluation")
        return values[0]

    la, lb = labels
    for col, what in (("suite_hash", "suites (by content)"), ("perception", "perceptions"),
                      ("shift", "domain shifts"), ("shift_params", "shift distributions")):
        if col not in a.columns or col not in b.columns:
            continue
        va, vb = one(a, col, la), one(b, col, lb)
        if col == "suite_hash" and (va is None or vb is None):
            raise VgpaError(f"{la if va is None else lb} was evaluated before suites were "
                            "known by content: its scenes cannot be paired")
        if col == "shift_params":
            va, vb = shift_digest(va), shift_digest(vb)
        if (va or "") != (vb or ""):
            shown = (short(va), short(vb)) if col == "suite_hash" else (va or "none",
                                                                        vb or "none")
            raise VgpaError(f"{la} and {lb} are on different {what} ({shown[0]} and "
                            f"{shown[1]}): their trials are not the same trials")


# ---------------------------------------------------------------------------- the comparison
@dataclass(frozen=True)
class PairedRow:
    """One level (or `all`) of a paired comparison."""

    level: str
    trials: int
    scenes: int
    success_a: float
    success_b: float
    difference: float
    """success_a − success_b."""
    low: float
    high: float
    """The 95 % interval of the difference (`paired_interval`)."""
    a_wins: int
    """b of McNemar's table: trials A harvested and B did not."""
    b_wins: int
    """c: trials B harvested and A did not."""
    mcnemar_p: float
    design_effect: float
    verdict: str
    mcnemar_agrees: bool
    """Does McNemar's test at 0.05 say what the interval says (a difference, or none)?"""


@dataclass(frozen=True)
class Comparison:
    labels: tuple[str, str]
    rows: tuple[PairedRow, ...]
    """Per level present (slight, moderate, dense), then `all`."""

    @property
    def overall(self) -> PairedRow:
        return self.rows[-1]

    def to_dict(self) -> dict:
        return {"a": self.labels[0], "b": self.labels[1], "confidence": 1 - ALPHA,
                "interval": "Newcombe square-and-add on Rao-Scott (scene) adjusted counts",
                "rows": [asdict(r) for r in self.rows], "verdict": self.overall.verdict}


def paired_row(pairs: pd.DataFrame, level: str, z: float = Z95) -> PairedRow:
    """The paired comparison of `pairs` (`pair_trials`' columns) as one row."""
    diff, low, high, deff = paired_interval(pairs, z)
    wins_a = int(((pairs.a == 1) & (pairs.b == 0)).sum())
    wins_b = int(((pairs.a == 0) & (pairs.b == 1)).sum())
    p = mcnemar_exact(wins_a, wins_b)
    said = verdict(low, high)
    return PairedRow(level=level, trials=len(pairs), scenes=pairs.scenario_id.nunique(),
                     success_a=float(pairs.a.mean()), success_b=float(pairs.b.mean()),
                     difference=diff, low=low, high=high, a_wins=wins_a, b_wins=wins_b,
                     mcnemar_p=p, design_effect=deff, verdict=said,
                     mcnemar_agrees=(p < ALPHA) == (said != NO_DIFFERENCE))


def compare_trials(a: pd.DataFrame, b: pd.DataFrame, labels: tuple[str, str] = ("A", "B")
                   ) -> Comparison:
    """Pair two evaluations' trials (`pair_trials`) and compare them per level and over
    all levels (the design effect of `all` is within levels: the levels are strata)."""
    pairs = pair_trials(a, b, labels)
    order = [lv for lv in LEVELS if lv in set(pairs.level)] + sorted(
        set(pairs.level) - set(LEVELS))
    rows = [paired_row(pairs[pairs.level == lv], lv) for lv in order]
    return Comparison(labels=labels, rows=(*rows, paired_row(pairs, ALL)))


def verdict_line(c: Comparison) -> str:
    """The one-line conclusion: `A better: run:3 harvests 4.4 points more than
    baseline:direct over all levels (95 % CI [1.1, 7.8]); McNemar p = 0.012 agrees`."""
    r, (la, lb) = c.overall, c.labels
    ci = f"95 % CI [{100 * r.low:+.1f}, {100 * r.high:+.1f}] points"
    agree = "agrees" if r.mcnemar_agrees else "disagrees"
    if r.verdict == NO_DIFFERENCE:
        return (f"no difference: {la} − {lb} = {100 * r.difference:+.1f} points over all "
                f"levels, {ci} contains 0; McNemar p = {r.mcnemar_p:.3g} {agree}")
    better, worse = (la, lb) if r.verdict == A_BETTER else (lb, la)
    return (f"{r.verdict}: {better} harvests {100 * abs(r.difference):.1f} points more than "
            f"{worse} over all levels ({la} − {lb}: {ci}); McNemar p = {r.mcnemar_p:.3g} "
            f"{agree}")


# ---------------------------------------------------------------------------- across seeds
@dataclass(frozen=True)
class Estimate:
    """A point estimate with its stratified-bootstrap interval."""

    value: float
    low: float
    high: float


def stratified_bootstrap(statistic: Callable[..., float], *scores: np.ndarray,
                         reps: int = REPS, seed: int = SEED, confidence: float = 1 - ALPHA
                         ) -> Estimate:
    """`statistic(*scores)` with rliable's stratified-bootstrap percentile interval: each
    (runs × tasks) matrix is resampled on its own, its runs drawn with replacement
    independently within every task (column), `reps` times; the interval is the
    (1 ± confidence)/2 percentiles of the resampled statistic. The draws are rliable's
    (`StratifiedBootstrap`, `StratifiedIndependentBootstrap`), from `RandomState(seed)`."""
    mats = [np.asarray(s, dtype=float) for s in scores]
    if any(m.ndim != 2 or m.shape[0] == 0 or m.shape[1] == 0 for m in mats):
        raise VgpaError("scores must be (seeds × tasks) matrices with a seed and a task")
    if reps < 1:
        raise VgpaError("the bootstrap needs at least one resample")
    rng = np.random.RandomState(seed)
    columns = [np.arange(m.shape[1])[None, :] for m in mats]
    values = np.empty(reps)
    for r in range(reps):
        values[r] = statistic(*(m[rng.choice(m.shape[0], m.shape, replace=True), col]
                                for m, col in zip(mats, columns)))
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return Estimate(float(statistic(*mats)), float(low), float(high))


def iqm(scores: np.ndarray, reps: int = REPS, seed: int = SEED) -> Estimate:
    """rliable's aggregate interquartile mean of a (seeds × tasks) matrix — the mean of the
    middle 50 % of all its scores (`scipy.stats.trim_mean(·, 0.25)`; of 0…7: 3.5) — with
    its stratified-bootstrap interval."""
    return stratified_bootstrap(metrics.aggregate_iqm, scores, reps=reps, seed=seed)


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS,
                               seed: int = SEED) -> Estimate:
    """rliable's P(X > Y): per task the Mann–Whitney U of X's seeds over Y's divided by
    n_x·n_y (ties count ½; equal columns 0.5), averaged over tasks; with its
    stratified-bootstrap interval (X and Y resampled independently)."""
    if np.shape(x)[1:] != np.shape(y)[1:]:
        raise VgpaError("X and Y must be scored on the same tasks")
    return stratified_bootstrap(metrics.probability_of_improvement, x, y, reps=reps,
                                seed=seed)


def seed_scores(evaluations: Sequence[pd.DataFrame], task: str = "level") -> np.ndarray:
    """The (seeds × tasks) success-rate matrix of one method: one evaluation per seed
    (`Store.trials_frame([id])`), a task per `task` value (`level`, or `scenario_id` for
    scenes), tasks in level order. Every seed must be scored on the same tasks."""
    if not evaluations:
        raise VgpaError("no evaluations to score")
    rates = [e.groupby(task)["success"].mean() for e in evaluations]
    tasks = set(rates[0].index)
    if any(set(r.index) != tasks for r in rates):
        raise VgpaError(f"the seeds' evaluations are not on the same {task}s")
    return np.array([[float(r[t]) for t in task_order(tasks)] for r in rates])


def task_order(tasks: set[str]) -> list[str]:
    """Tasks in level order, any others after them sorted (the columns of `seed_scores`)."""
    return [t for t in LEVELS if t in tasks] + sorted(tasks - set(LEVELS))


@dataclass(frozen=True)
class SeedComparison:
    """Two methods of several runs each (one evaluation a run), across seeds."""

    labels: tuple[str, str]
    runs: tuple[int, int]
    tasks: tuple[str, ...]
    """The tasks of the score matrices (the levels)."""
    iqm_a: Estimate
    iqm_b: Estimate
    improvement: Estimate
    """P(A > B), rliable's probability of improvement."""
    reps: int
    seed: int

    def to_dict(self) -> dict:
        return {"a": self.labels[0], "b": self.labels[1], "runs": list(self.runs),
                "tasks": list(self.tasks), "confidence": 1 - ALPHA,
                "interval": f"rliable's stratified bootstrap, {self.reps} resamples, seed "
                            f"{self.seed}",
                "iqm_a": asdict(self.iqm_a), "iqm_b": asdict(self.iqm_b),
                "probability_of_improvement": asdict(self.improvement)}


def compare_seeds(a: Sequence[pd.DataFrame], b: Sequence[pd.DataFrame],
                  labels: tuple[str, str] = ("A", "B"), reps: int = REPS, seed: int = SEED
                  ) -> SeedComparison:
    """rliable's IQM of each side and the probability that A improves on B, levels as tasks
    (`seed_scores`), with their stratified-bootstrap intervals (`iqm`,
    `probability_of_improvement`). Every evaluation must be on the same suite content,
    perception and shift as A's first (`_same_protocol`), and on the same levels."""
    if not a or not b:
        raise VgpaError("each side needs at least one evaluation")
    frames = [*a, *b]
    names = [f"{labels[0]} #{i + 1}" for i in range(len(a))] + [
        f"{labels[1]} #{i + 1}" for i in range(len(b))]
    for frame, name in zip(frames[1:], names[1:]):
        _same_protocol(frames[0], frame, (names[0], name))
    scores = seed_scores(frames)
    tasks = task_order(set(frames[0]["level"]))
    sa, sb = scores[:len(a)], scores[len(a):]
    return SeedComparison(labels=labels, runs=(len(a), len(b)), tasks=tuple(tasks),
                          iqm_a=iqm(sa, reps, seed), iqm_b=iqm(sb, reps, seed),
                          improvement=probability_of_improvement(sa, sb, reps, seed),
                          reps=reps, seed=seed)


def pooled_pairs(a: Sequence[pd.DataFrame], b: Sequence[pd.DataFrame]
                 ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The i-th evaluation of A paired with the i-th of B, all pairs as one: each trial's
    scene named `i:scene` on both sides, so `compare_trials` pairs (i, scene, trial) and
    counts each (i, scene) as one cluster (what the push bench's table pools by seed)."""
    if len(a) != len(b):
        raise VgpaError(f"pooling pairs needs as many evaluations of A as of B ({len(a)} and "
                        f"{len(b)})")

    def pool(frames: Sequence[pd.DataFrame]) -> pd.DataFrame:
        return pd.concat([f.assign(scenario_id=f"{i}:" + f["scenario_id"])
                          for i, f in enumerate(frames)], ignore_index=True)

    return pool(a), pool(b)
