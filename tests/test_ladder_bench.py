"""Issue 32: the ladder's learners on rung 1 (`stand`), a tiny env-step budget each: the
budget is what they take, the result has its curve, its diagnostics are in range, and no
demonstration or scripted action went into the training."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th

from vgpa_cli.evaluation import ladder_diagnostics as D
from vgpa_cli.evaluation.ladder_diagnostics import mc_returns
from vgpa_cli.methods.imitation.ladder import LEARNERS, train_on_rung
from vgpa_cli.methods.imitation.bench import Bench
from vgpa_cli.training.config import resolve_world
from vgpa_cli.training.methods import method_config

STAND = Path(__file__).resolve().parents[1] / "scenarios" / "ladder" / "stand"
BUDGET = 150


def _bench(seed: int = 0) -> Bench:
    cfg = method_config("vgpa", "default", seed=seed).replace(
        run={"scenarios": str(STAND / "train"), "validation_scenes": 2},
        low={"learning_starts": 60})
    bench = Bench.make(cfg, resolve_world({"task": {"push_goal": "chain"}}),
                       log=lambda *_: None)
    bench.workers = 1
    return bench


@pytest.mark.parametrize("learner", [x for x in LEARNERS if x != "tqc-zoo"])  # tqc-zoo: tqc's
def test_a_learner_trains_on_rung_1_within_its_budget_by_reward_alone(learner):  # code, 3 × 512
    if learner.startswith("tqc"):
        pytest.importorskip("sb3_contrib")
    bench = _bench()
    try:
        _, model, r = train_on_rung(learner, bench, BUDGET, probe_trials=1, critic_scenes=1)
    finally:
        bench.env.close()
    assert r["env_steps"] == BUDGET == bench.push_steps and model.num_timesteps == BUDGET
    assert r["demonstrations"] == 0 and r["scripted_actions"] == 0
    assert r["updates"] > 0  # past the warm-up, it learnt
    curve = r["curve"]
    assert curve and curve[-1]["push_steps"] == BUDGET
    assert all(0.0 <= p["reached"] <= 1.0 for p in curve)
    d = r["diagnostics"]
    assert 0.0 <= d["contact_share"] <= 1.0
    assert 0.0 <= d["her_positive"] <= 1.0 and 0.0 <= d["real_positive"] <= 1.0
    assert d["her_sampled"] > 0 and d["critic_steps"] > 0
    assert np.isfinite(d["critic_mean_error"]) and d["critic_abs_error"] >= abs(
        d["critic_mean_error"]) - 1e-9
    # the error as a fraction of the return's range, (Q − G)(1 − γ)/(r_max − r_min)
    scale = (1.0 - float(model.gamma)) / D.REWARD_RANGE
    assert d["critic_mean_error_normalised"] == pytest.approx(d["critic_mean_error"] * scale)
    assert d["critic_abs_error_normalised"] == pytest.approx(d["critic_abs_error"] * scale)
    assert 0.0 <= d["reachable_start"] <= 1.0 and d["reachable_probes"] >= 1


def test_the_rlpd_learner_has_layer_norm_critics_and_a_random_pair_target():
    from vgpa_cli.methods.imitation.reward_arms import _option_vec_env, _rl_model
    from vgpa_cli.rl.rlpd import CRITICS, TARGET_PAIR, UPDATE_RATIO

    bench = _bench()
    try:
        model = _rl_model("sac-rlpd", bench, _option_vec_env(bench))
    finally:
        bench.env.close()
    assert model.update_ratio == UPDATE_RATIO >= 4
    assert len(model.critic.q_networks) == CRITICS
    assert all(any(isinstance(m, th.nn.LayerNorm) for m in q) for q in model.critic.q_networks)
    space = model.observation_space
    obs = {k: th.zeros((3, *space[k].shape)) for k in space.spaces}
    a = th.zeros((3, 5))
    assert len(model.critic(obs, a)) == CRITICS
    assert model.target_pair == TARGET_PAIR  # the compiled target's random pair
    assert model.stochastic_options() == {"pair": TARGET_PAIR}
    assert set(model.actor.features_extractor.keys) == {"observation", "desired_goal"}


def test_the_monte_carlo_return_continues_the_last_reward():
    g = mc_returns([-1.0, -1.0, 0.0], 0.5)
    assert np.allclose(g, [-1.5, -1.0, 0.0])
    g = mc_returns([-1.0, -1.0], 0.5)  # cut by its cap: it keeps failing
    assert np.allclose(g, [-2.0, -2.0])


def test_the_table_reads_the_record_and_draws_a_curve_per_rung(tmp_path, monkeypatch):
    import importlib.util
    import json
    from types import SimpleNamespace

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "ladder.py"
    spec = importlib.util.spec_from_file_location("ladder_bench", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    monkeypatch.chdir(tmp_path)
    record = tmp_path / "results" / "ladder"
    record.mkdir(parents=True)
    monkeypatch.setattr(bench, "RECORD", record)
    monkeypatch.setattr(bench, "OUT", tmp_path / "reports" / "ladder")
    diag = dict.fromkeys(("contact_share", "her_positive", "real_positive", "reachable_start",
                          "reachable_visited"), 0.5)
    run = {"learner": "ddpg", "rung": "stand", "seed": 0, "budget_steps": 300,
           "env_steps": 300, "sub_goal_reached": 0.1, "harvest": 0.4, "s_per_1000_steps": 14.0,
           "curve": [{"trials": 2, "push_steps": 300, "reached": 0.1}],
           "diagnostics": {**diag, "critic_mean_error": 3.0, "critic_abs_error": 4.0}}
    ref = {"learner": "none", "rung": "stand", "seed": 0, "budget_steps": 0, "env_steps": 0,
           "reference": True, "sub_goal_reached": float("nan"), "harvest": 0.0}
    (record / "ddpg-stand-s0.json").write_text(json.dumps(run))
    (record / "none-stand.json").write_text(json.dumps(ref))
    bench.table(SimpleNamespace())
    md = (tmp_path / "reports" / "ladder.md").read_text()
    assert "| ddpg | stand | 1 | 300 | 10.0 | 40.0 | 50.0 |" in md and "| none | stand |" in md
    assert (record / "curve-stand.png").is_file() and (record / "table.md").is_file()
    assert md.count("re-read") >= 2  # the row, and the caption that says what it means


def test_older_rows_are_re_read_as_the_buffer_laid_them_out():
    """The old diagnostic read a batch's first 80 % as relabelled; SB3 puts the real 20 %
    first. Every real transition failing and every relabelled one succeeding, it reported
    real+ 100 % and HER+ 75 % (the issue's own check): re-read, HER+ 100 %, real+ 0 %; and
    the reverse. New rows (with the normalised critic error) are left as they are."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "ladder.py"
    spec = importlib.util.spec_from_file_location("ladder_bench_reread", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    d, again = bench.reread("ddpg", {"her_positive": 0.75, "real_positive": 1.0,
                                     "critic_mean_error": 20.0})
    assert again and d["her_positive"] == 1.0 and abs(d["real_positive"]) < 1e-9
    assert abs(d["critic_mean_error_normalised"] - 0.4) < 1e-9  # 20 · (1 − 0.98)
    d, _ = bench.reread("tqc", {"her_positive": 0.25, "real_positive": 0.0,
                                "critic_mean_error": 2.0})
    assert d["her_positive"] == 0.0 and abs(d["real_positive"] - 1.0) < 1e-9
    assert abs(d["critic_mean_error_normalised"] - 0.1) < 1e-9  # 2 · (1 − 0.95)
    new = {"her_positive": 0.3, "real_positive": 0.1, "critic_mean_error": 1.0,
           "critic_mean_error_normalised": 0.02}
    assert bench.reread("ddpg", new) == (new, False)


class _Goals:
    """A goal env for a hand-built HER buffer: the reward of a goal pair is `success` (0) or
    −1 whatever the goals, so every relabelled transition gets that reward."""

    def __init__(self, success: bool) -> None:
        self.value = 0.0 if success else -1.0

    def env_method(self, name, achieved, desired, infos, indices=None):
        assert name == "compute_reward"
        return [np.full(len(achieved), self.value, np.float32)]


@pytest.mark.parametrize("real_ok,relabelled_ok", [(False, True), (True, False)])
def test_her_shares_come_from_the_buffers_own_record(real_ok, relabelled_ok):
    """Issue 38: the success shares of real and relabelled transitions, on a buffer whose
    answers are known — every real transition fails and every relabelled one succeeds, and
    the reverse. (Read by position, SB3 2.9's real-rows-first batches swapped them.)"""
    from gymnasium import spaces

    from vgpa_cli.rl.her import HerBuffer

    box = spaces.Box(-1, 1, (3,), np.float32)
    space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
    buf = HerBuffer(200, space, spaces.Box(-1, 1, (2,), np.float32), _Goals(relabelled_ok),
                    n_sampled_goal=4)
    rng = np.random.default_rng(0)
    for t in range(120):
        obs = {k: rng.uniform(-1, 1, (1, 3)).astype(np.float32) for k in space.spaces}
        buf.add(obs, obs, rng.uniform(-1, 1, (1, 2)).astype(np.float32),
                np.array([0.0 if real_ok else -1.0]), np.array([t % 12 == 11]), [{}])
    before = buf.rng.bit_generator.state
    d = D.her_positive(buf, n=1000)
    assert d["her_positive"] == float(relabelled_ok) and d["real_positive"] == float(real_ok)
    assert d["her_sampled"] == int(buf.her_ratio * 1000)
    assert buf.rng.bit_generator.state == before  # the diagnostic draws nothing for training
