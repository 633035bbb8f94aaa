"""Paired comparisons (`evaluation.compare`, `vgpa compare`): known answers on hand-made
outcome tables, the refusals, rliable's across-seed estimates, and the command end to end."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest
from typer.testing import CliRunner

from tests.conftest import COMMITTED, copy_scenes, hand_eval
from vgpa_cli.cli.app import app
from vgpa_cli.db import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.compare import (
    A_BETTER, B_BETTER, NO_DIFFERENCE, compare_trials, design_effect, iqm, mcnemar_exact,
    newcombe_interval, pair_trials, paired_interval, probability_of_improvement, seed_scores,
)
from vgpa_cli.scenarios.io import load_suite


def table(outcomes: dict[str, list[list[int]]], **columns) -> pd.DataFrame:
    """A trial table like `Store.trials_frame([id])`: per level, per scene its trials'
    successes (`{"dense": [[1, 1, 0], [0, 0, 0]]}`: two dense scenes of three trials)."""
    rows = [{"scenario_id": f"{level}-{s:03d}", "level": level, "trial": k, "success": ok,
             "failure_reason": None if ok else "timeout", **columns}
            for level, scenes in outcomes.items() for s, trials in enumerate(scenes)
            for k, ok in enumerate(trials)]
    return pd.DataFrame(rows)


PROTOCOL = {"suite_hash": "ab" * 32, "perception": "state", "shift": "", "shift_params": None}


# ---------------------------------------------------------------------------- McNemar
@pytest.mark.parametrize("b, c, p", [
    (1, 0, 1.0), (0, 5, 0.0625), (2, 10, 2 * (1 + 12 + 66) / 2 ** 12), (0, 0, 1.0),
    (5, 5, 1.0), (10, 2, 0.03857421875),
])
def test_mcnemar_exact_p_of_known_tables(b, c, p):
    assert mcnemar_exact(b, c) == pytest.approx(p, abs=1e-15)


def test_mcnemar_exact_is_scipys_two_sided_binomial_test_of_the_discordant_pairs():
    for b in range(0, 16):
        for c in range(0, 16):
            if b + c:
                want = binomtest(b, b + c, 0.5, alternative="two-sided").pvalue
                assert mcnemar_exact(b, c) == pytest.approx(want, rel=1e-9), (b, c)


# ---------------------------------------------------------------------------- the interval
def test_newcombe_interval_is_the_published_one():
    # Cavo et al. 2012 (complete response before / after consolidation), as in Fagerland,
    # Lydersen & Laake, Statistical Analysis of Contingency Tables (2017), ch. 8:
    # estimate -0.0621, 95 % CI -0.1186 to -0.0046
    low, high = newcombe_interval(59, 6, 16, 80)
    assert (round(low, 4), round(high, 4)) == (-0.1186, -0.0046)


def test_identical_policies_differ_by_nothing():
    t = table({"slight": [[1, 1, 1], [1, 0, 1]], "moderate": [[1, 1, 0], [0, 0, 0]],
               "dense": [[0, 1, 0], [1, 1, 1]]}, **PROTOCOL)
    c = compare_trials(t, t.copy())
    assert [r.level for r in c.rows] == ["slight", "moderate", "dense", "all"]
    for r in c.rows:
        assert r.difference == 0 and r.low < 0 < r.high
        assert (r.a_wins, r.b_wins, r.mcnemar_p) == (0, 0, 1.0)
        assert r.verdict == NO_DIFFERENCE and r.mcnemar_agrees
    assert c.overall.trials == 18 and c.overall.scenes == 6


def test_a_winning_every_trial_of_a_level_where_b_fails_is_a_better():
    ten = [[1, 1, 1]] * 10
    a = table({"slight": ten, "moderate": ten, "dense": ten}, **PROTOCOL)
    b = table({"slight": ten, "moderate": ten, "dense": [[0, 0, 0]] * 10}, **PROTOCOL)
    c = compare_trials(a, b)
    rows = {r.level: r for r in c.rows}
    assert rows["dense"].verdict == A_BETTER and rows["dense"].low > 0
    assert (rows["dense"].a_wins, rows["dense"].b_wins) == (30, 0)
    assert rows["dense"].mcnemar_p == pytest.approx(2 / 2 ** 30) and rows["dense"].mcnemar_agrees
    assert rows["slight"].verdict == NO_DIFFERENCE
    assert c.overall.verdict == A_BETTER and c.overall.difference == pytest.approx(1 / 3)
    assert compare_trials(b, a).overall.verdict == B_BETTER  # the sides swap the sign


def test_one_discordant_trial_is_no_difference():
    a = table({"dense": [[1]]}, **PROTOCOL)
    b = table({"dense": [[0]]}, **PROTOCOL)
    r = compare_trials(a, b).overall
    assert r.difference == 1 and r.low < 0 and r.verdict == NO_DIFFERENCE
    assert r.mcnemar_p == 1.0 and r.mcnemar_agrees


def test_three_identical_trials_of_a_scene_weigh_as_one():
    once = {"slight": [[1], [1], [0], [1], [1]], "dense": [[1], [0], [1], [1], [0]]}
    other = {"slight": [[0], [1], [0], [0], [1]], "dense": [[0], [0], [0], [1], [1]]}
    thrice = {lv: [t * 3 for t in scenes] for lv, scenes in once.items()}
    other3 = {lv: [t * 3 for t in scenes] for lv, scenes in other.items()}
    single = pair_trials(table(once), table(other))
    tripled = pair_trials(table(thrice), table(other3))
    assert design_effect(single) == pytest.approx(1.0)
    assert design_effect(tripled) == pytest.approx(3.0)
    assert paired_interval(tripled) == pytest.approx((*paired_interval(single)[:3], 3.0))


def test_trials_that_disagree_within_a_scene_leave_the_trial_count_alone():
    # every scene: A wins one trial of three, never the others — no scene is unlike another
    a = table({"moderate": [[1, 1, 1]] * 6}, **PROTOCOL)
    b = table({"moderate": [[0, 1, 1]] * 6}, **PROTOCOL)
    assert design_effect(pair_trials(a, b)) == 1.0


@pytest.mark.parametrize("change, message", [
    (lambda b: b[b.trial != 2], "not on the same scenes and trials: 2 (scene, trial) only in "
                                "A, 0 only in B"),
    (lambda b: b.assign(suite_hash="cd" * 32), "different suites (by content)"),
    (lambda b: b.assign(perception="camera"), "different perceptions"),
    (lambda b: b.assign(shift="stem"), "different domain shifts"),
    (lambda b: b.assign(suite_hash=None), "before suites were known by content"),
    (lambda b: pd.concat([b, b.iloc[:1]]), "more than one trial"),
])
def test_trials_that_are_not_the_same_trials_are_refused(change, message):
    a = table({"slight": [[1, 1, 1]], "dense": [[0, 1, 0]]}, **PROTOCOL)
    b = table({"slight": [[1, 0, 1]], "dense": [[0, 1, 1]]}, **PROTOCOL)
    with pytest.raises(VgpaError) as e:
        compare_trials(a, change(b))
    assert message in str(e.value)


# ---------------------------------------------------------------------------- across seeds
def test_iqm_of_a_known_matrix_with_a_reproducible_interval():
    scores = np.arange(8.0).reshape(4, 2)  # 4 seeds × 2 tasks: the middle 50 % is 2…5
    state = np.random.get_state()[1].copy()
    first, second = iqm(scores, reps=200, seed=3), iqm(scores, reps=200, seed=3)
    assert first.value == 3.5 and first == second
    assert first.low <= 3.5 <= first.high and first.low < first.high
    assert (np.random.get_state()[1] == state).all()  # the global RNG is left alone
    assert iqm(scores, reps=200, seed=4) != first


def test_probability_of_improvement_of_known_matrices():
    x, y = np.array([[3.0], [1.0], [4.0]]), np.array([[2.0], [2.0]])
    est = probability_of_improvement(x, y, reps=100)
    assert est.value == pytest.approx(4 / 6)  # U = 2 + 0 + 2 of 3·2 pairs
    assert est == probability_of_improvement(x, y, reps=100)
    assert probability_of_improvement(x + 10, y, reps=50).value == 1.0
    same = probability_of_improvement(y, y, reps=50)
    assert (same.value, same.low, same.high) == (0.5, 0.5, 0.5)


def test_seed_scores_are_per_seed_success_rates_by_level():
    s0 = table({"dense": [[1, 0]], "slight": [[1, 1]]})
    s1 = table({"slight": [[0, 1]], "dense": [[0, 0]]})
    assert seed_scores([s0, s1]).tolist() == [[1.0, 0.5], [0.5, 0.0]]  # slight, dense
    with pytest.raises(VgpaError, match="same levels"):
        seed_scores([s0, table({"slight": [[1]]})])


def seeds(rates: list[list[float]], n: int = 4, **columns) -> list[pd.DataFrame]:
    """One hand-made evaluation per seed: per level (slight, moderate, dense) `n` scenes of one
    trial, the first `rate·n` harvested."""
    levels = ("slight", "moderate", "dense")
    return [table({lv: [[int(k < round(r * n))] for k in range(n)] for lv, r in zip(levels, row)},
                  **{**PROTOCOL, **columns}) for row in rates]


A_RATES = [[1, 1, 0.75], [1, 0.75, 0.75], [1, 1, 1]]
B_RATES = [[0.75, 0.5, 0.5], [0.5, 0.5, 0.25], [0.75, 0.75, 0.5]]


def test_compare_seeds_of_hand_made_tables():
    from vgpa_cli.evaluation.compare import compare_seeds

    c = compare_seeds(seeds(A_RATES), seeds(B_RATES), ("A", "B"), reps=300)
    # IQM: the middle of 9 scores (2 trimmed each end); A's .75 1 1 1 1, B's .5 .5 .5 .5 .75
    assert c.iqm_a.value == pytest.approx(0.95) and c.iqm_b.value == pytest.approx(0.55)
    # P(A > B): slight 9/9, moderate (6 + 2.5)/9, dense 9/9, averaged over the 3 levels
    assert c.improvement.value == pytest.approx((1 + 8.5 / 9 + 1) / 3)
    assert c.tasks == ("slight", "moderate", "dense") and c.runs == (3, 3)
    assert c.iqm_a == iqm(np.array(A_RATES), reps=300)  # rliable's draws, nothing else
    assert c.improvement == probability_of_improvement(np.array(A_RATES), np.array(B_RATES),
                                                       reps=300)
    assert c.iqm_b.low < c.iqm_b.value < c.iqm_b.high < c.iqm_a.low
    back = compare_seeds(seeds(B_RATES), seeds(A_RATES), reps=300).improvement.value
    assert back == pytest.approx(1 - c.improvement.value)
    with pytest.raises(VgpaError, match="different suites"):
        compare_seeds(seeds(A_RATES), seeds(B_RATES, suite_hash="cd" * 32), reps=10)
    with pytest.raises(VgpaError, match="same levels"):
        compare_seeds(seeds(A_RATES), [table({"slight": [[1]]}, **PROTOCOL)], reps=10)


def test_pooled_pairs_pair_the_i_th_of_a_with_the_i_th_of_b():
    from vgpa_cli.evaluation.compare import pooled_pairs

    a, b = seeds(A_RATES), seeds(B_RATES)
    pa, pb = pooled_pairs(a, b)
    c = compare_trials(pa, pb)
    assert c.overall.trials == 36 and c.overall.scenes == 36  # 3 pairs × 12 scenes
    assert c.overall.success_a == pytest.approx(np.mean(A_RATES))
    assert c.overall.difference == pytest.approx(np.mean(A_RATES) - np.mean(B_RATES))
    # pair i's discordant trials are pair i's own: the same as comparing it alone
    alone = [compare_trials(x, y).overall for x, y in zip(a, b)]
    assert c.overall.a_wins == sum(r.a_wins for r in alone)
    assert c.overall.b_wins == sum(r.b_wins for r in alone)
    with pytest.raises(VgpaError, match="as many evaluations"):
        pooled_pairs(a, b[:2])


# ---------------------------------------------------------------------------- the command
def run(*args: str):
    r = CliRunner().invoke(app, ["compare", *args])
    return r, r.output


def test_compare_two_stored_evaluations(tmp_path):
    url = f"sqlite:///{tmp_path / 'c.db'}"
    store = Store(url)
    scen = load_suite(COMMITTED / "test")
    a = hand_eval(store, "scripted-push", scen, None, [1] * len(scen), perception="state")
    b = hand_eval(store, "direct", scen, None, [int(s.level != "dense") for s in scen],
                  perception="state")
    out = tmp_path / "c.json"
    r, text = run(f"eval:{a}", f"eval:{b}", "--db", url, "--json", str(out),
                  "--purpose", "a test")
    assert r.exit_code == 0, text
    assert "A better" in text.splitlines()[-2] + text.splitlines()[-1]
    doc = json.loads(out.read_text())
    rows = {row["level"]: row for row in doc["rows"]}
    assert doc["verdict"] == A_BETTER and doc["purpose"] == "a test"
    assert rows["dense"]["a_wins"] == 20 and rows["dense"]["low"] > 0
    assert rows["slight"]["verdict"] == NO_DIFFERENCE
    assert rows["all"]["difference"] == pytest.approx(1 / 3)
    assert [e["id"] for e in doc["evaluations"]] == [a, b]


def test_compare_two_baselines_for_real_then_reuses_their_evaluations(suite3, tmp_path):
    url = f"sqlite:///{tmp_path / 'r.db'}"
    args = ["baseline:direct", "baseline:scripted-push", "--suite", str(suite3), "--trials",
            "1", "--db", url]
    r, text = run(*args)
    assert r.exit_code == 0, text
    evs = Store(url).list_evaluations()
    assert [(e.method, e.n_trials, e.finished) for e in evs] == [
        ("direct", 3, True), ("scripted-push", 3, True)]
    assert "(new)" in text and "McNemar p" in text and "verdict" in text
    r, text = run(*args, "--no-evaluate")
    assert r.exit_code == 0, text
    assert len(Store(url).list_evaluations()) == 2 and text.count("(reused)") == 2


@pytest.mark.parametrize("args, message", [
    (["run:41", "baseline:direct"], "unknown run id 41"),
    (["baseline:direct", "run:41"], "unknown run id 41"),
    (["teleport", "baseline:direct"], "'teleport' is not a policy"),
    (["run:x", "baseline:direct"], "run:ID takes a number"),
    (["baseline:teleport", "baseline:direct"], "unknown baseline"),
    (["baseline:direct", "baseline:oracle", "--no-evaluate"], "has no finished evaluation"),
    (["baseline:direct", "baseline:direct", "--perception", "sonar"], "unknown perception"),
])
def test_bad_input_is_one_line_exit_2(args, message, suite3, tmp_path):
    url = f"sqlite:///{tmp_path / 'x.db'}"
    r, text = run(*args, "--suite", str(suite3), "--db", url)
    assert r.exit_code == 2, text
    assert message in text and text.count("error:") == 1 and "Traceback" not in text
    assert Store(url).list_evaluations() == []  # both sides are checked before anything runs


def test_stored_evaluations_of_two_suites_are_refused(tmp_path):
    url = f"sqlite:///{tmp_path / 'c.db'}"
    store = Store(url)
    scen = load_suite(COMMITTED / "test")
    a = hand_eval(store, "direct", scen[:3], None, [1, 1, 1], perception="state")
    b = hand_eval(store, "direct", scen[3:6], None, [1, 1, 1], perception="state")
    first3 = copy_scenes(tmp_path / "first3", [s.id for s in scen[:3]])
    for args, message in (([f"eval:{a}", f"eval:{b}"], "different suites (by content)"),
                          ([f"eval:{a}", "eval:99"], "unknown evaluation id 99"),
                          ([f"eval:{a}", "baseline:direct"], "--suite DIR is needed"),
                          ([f"eval:{a}", f"eval:{b}", "--suite", str(first3)],
                           f"eval:{b} is on suite"),
                          ([f"eval:{a}", "baseline:direct", "--suite", str(first3)],
                           "give --perception state --trials 1")):
        r, text = run(*args, "--db", url)
        assert r.exit_code == 2 and message in text and "Traceback" not in text, text
    assert len(store.list_evaluations()) == 2


def _hand_seeds(store, method: str, scen, rates: list[list[float]]) -> list[int]:
    """One evaluation per seed of `scen` (20 scenes a level, one trial): the first
    rate·20 scenes of each level harvested."""
    ids = []
    for row in rates:
        rate = dict(zip(("slight", "moderate", "dense"), row))
        index = {lv: 0 for lv in rate}
        oks = []
        for s in scen:
            oks.append(int(index[s.level] < round(rate[s.level] * 20)))
            index[s.level] += 1
        ids.append(hand_eval(store, method, scen, None, oks, perception="state"))
    return ids


def test_compare_over_seeds_prints_iqm_and_probability_of_improvement(tmp_path):
    from vgpa_cli.evaluation.compare import compare_seeds, pooled_pairs

    url = f"sqlite:///{tmp_path / 's.db'}"
    store = Store(url)
    scen = load_suite(COMMITTED / "test")
    a = _hand_seeds(store, "scripted-push", scen, A_RATES)
    b = _hand_seeds(store, "direct", scen, B_RATES)
    out = tmp_path / "s.json"
    side_a, side_b = ",".join(f"eval:{i}" for i in a), ",".join(f"eval:{i}" for i in b)
    r, text = run(side_a, side_b, "--db", url, "--json", str(out))
    assert r.exit_code == 0, text
    doc = json.loads(out.read_text())
    frames = [store.trials_frame([i]) for i in a], [store.trials_frame([i]) for i in b]
    want = compare_seeds(*frames, (side_a, side_b))
    got = doc["across_seeds"]
    assert got["iqm_a"] == {"value": want.iqm_a.value, "low": want.iqm_a.low,
                            "high": want.iqm_a.high}
    assert got["iqm_a"]["value"] == pytest.approx(0.95) and got["iqm_b"]["value"] == (
        pytest.approx(0.55))
    assert got["probability_of_improvement"]["value"] == pytest.approx((2 + 8.5 / 9) / 3)
    e = want.improvement
    flat = " ".join(text.split())
    assert f"IQM A (3 runs) {100 * want.iqm_a.value:.1f} [{100 * want.iqm_a.low:.1f}, " in flat
    assert f"P(A > B) {e.value:.2f} [{e.low:.2f}, {e.high:.2f}]" in flat
    assert "stratified bootstrap, 2000 resamples, seed 0" in flat
    pooled = compare_trials(*pooled_pairs(*frames))  # and the pooled pairs, paired per level
    assert doc["pooled"] and doc["rows"][-1]["difference"] == pooled.overall.difference
    assert [row["level"] for row in doc["rows"]] == ["slight", "moderate", "dense", "all"]
    assert [ev["id"] for ev in doc["evaluations"]] == [*a, *b]
    r, text = run(side_a, f"eval:{b[0]},eval:{b[1]}", "--db", url)  # 3 against 2: not paired
    assert r.exit_code == 0 and "not paired" in text and "P(A > B)" in text, text
    r, text = run(side_a, f"eval:{b[0]},eval:{b[0]}", "--db", url)
    assert r.exit_code == 2 and "named twice" in text, text


def test_the_teacher_topic_s_iqm_and_poi_are_what_compare_prints_on_the_record(tmp_path):
    """Every row of docs/decisions/teacher.md that quotes `vgpa compare A1,… B1,…` holds
    the IQMs and the probability of improvement that command prints on the record."""
    import re
    import shutil

    record = tmp_path / "record.db"
    shutil.copy(COMMITTED.parent / "results" / "vgpa-results.db", record)
    doc = (COMMITTED.parent / "docs" / "decisions" / "teacher.md").read_text()
    rows = [line for line in doc.splitlines()
            if line.startswith("|") and re.search(r"vgpa compare \S+,\S+ \S+,\S+", line)]
    assert len(rows) >= 2
    for line in rows:
        a, b = re.search(r"vgpa compare (\S+,\S+) (\S+,\S+?)`", line).groups()
        out = tmp_path / "c.json"
        r, text = run(a, b, "--db", f"sqlite:///{record}", "--json", str(out))
        assert r.exit_code == 0, text
        got = json.loads(out.read_text())["across_seeds"]
        for key in ("iqm_a", "iqm_b"):
            e = got[key]
            assert f"{100 * e['value']:.1f} [{100 * e['low']:.1f}, {100 * e['high']:.1f}]" in line
        e = got["probability_of_improvement"]
        assert f"{e['value']:.2f} [{e['low']:.2f}, {e['high']:.2f}]" in line, line
