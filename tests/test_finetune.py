"""Issue 25: reward fine-tuning that keeps its imitation start — IBRL's choice between two
actors and the residual policy's sum, on hand-made networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from torch import nn

from vgpa_cli.rl.dpg import anchor_loss, pair_min
from vgpa_cli.rl.ibrl import RESIDUAL_SCALE, ResidualMu, ibrl_choice, residual_action
from vgpa_cli.rl.jaxrt import jax


class Const(nn.Module):
    """An actor that proposes one fixed action whatever it sees."""

    def __init__(self, action):
        super().__init__()
        self.a = th.tensor(action, dtype=th.float32)

    def forward(self, obs):
        n = next(iter(obs.values())).shape[0]
        return self.a.expand(n, -1)


class Bowl(nn.Module):
    """Two critics valuing an action by its distance to a best action, −‖a − a*‖ (the second
    a little lower): the action nearer a* is worth more."""

    def __init__(self, best):
        super().__init__()
        self.best = th.tensor(best, dtype=th.float32)

    def forward(self, obs, actions):
        q = -(actions - self.best).norm(dim=1, keepdim=True)
        return q, q - 0.1


def test_ibrl_picks_the_proposal_the_critic_values_more():
    a_il = th.tensor([[0.5, 0.0], [0.5, 0.0], [0.2, 0.2]])
    a_rl = th.tensor([[-0.5, 0.0], [0.9, 0.1], [0.1, 0.1]])
    q_il = th.tensor([[-1.0], [-3.0], [-2.0]])
    q_rl = th.tensor([[-2.0], [-1.0], [-2.0]])
    a, il = ibrl_choice(q_il, q_rl, a_il, a_rl)
    assert il.squeeze(1).tolist() == [True, False, True]  # a tie keeps the imitation action
    assert th.equal(a, th.stack([a_il[0], a_rl[1], a_il[2]]))


def test_ibrl_acts_with_the_better_actor():
    """A FineTuneDDPG with hand-made actors and critics: its greedy action is the imitation
    actor's where that is nearer the critic's best, the RL actor's otherwise (the TD target's
    choice between the two is the compiled update's, checked against its torch reference in
    tests/test_fast_updates.py)."""
    from vgpa_cli.rl.ibrl import FineTuneDDPG

    model = FineTuneDDPG.__new__(FineTuneDDPG)  # only the parts the rules read
    obs = {"observation": th.zeros(1, 3)}
    for best, expect in (((0.4, 0.0, 0, 0, 0), "il"), ((-0.6, 0.0, 0, 0, 0), "rl")):
        model.il_actor = Const([0.5, 0.0, 0, 0, 0])
        model.actor = model.actor_target = Const([-0.5, 0.0, 0, 0, 0])
        model.critic = model.critic_target = Bowl(best)
        a = model.greedy(obs)
        want = model.il_actor(obs) if expect == "il" else model.actor(obs)
        assert th.equal(a, want)
    model.il_actor = None  # no imitation actor: the RL actor alone
    assert th.equal(model.greedy(obs), model.actor(obs))


def test_the_residual_adds_a_bounded_correction_and_starts_as_its_base():
    base = nn.Sequential(nn.Linear(2, 2), nn.Tanh())
    with th.no_grad():
        base[0].weight.copy_(th.tensor([[1.0, 0.0], [0.0, -1.0]]))
        base[0].bias.zero_()
    res = nn.Sequential(nn.Linear(2, 4), nn.ReLU(), nn.Linear(4, 2))
    mu = ResidualMu(base, res)
    f = th.tensor([[0.3, 0.4], [2.0, -2.0]])
    assert th.allclose(mu(f), base(f))  # the last layer starts at zero: the start itself
    with th.no_grad():
        res[2].bias.copy_(th.tensor([1.0, -0.5]))  # a correction of tanh(1), tanh(−0.5)
    want = (base(f) + RESIDUAL_SCALE * th.tanh(th.tensor([1.0, -0.5]))).clamp(-1, 1)
    assert th.allclose(mu(f), want)
    assert th.allclose(residual_action(th.tensor([[0.9]]), th.tensor([[1.0]])),
                       th.tensor([[1.0]]))  # kept within the action limits
    # only the correction learns
    assert all(not p.requires_grad for p in mu.base.parameters())
    mu(f).sum().backward()
    assert res[2].bias.grad is not None and base[0].weight.grad is None


def test_the_ensemble_target_is_the_minimum_of_a_random_pair():
    v = np.array([[1.0, -2.0, 3.0, 0.5]], np.float32)
    key = jax().random.PRNGKey(3)
    idx = np.asarray(jax().random.permutation(key, 4))[:2]
    assert float(pair_min(v, key, 2)[0, 0]) == min(v[0, idx].tolist())
    assert float(pair_min(v[:, :2], key, 2)[0, 0]) == -2.0  # two critics: the minimum of both
    assert float(pair_min(v, key, 0)[0, 0]) == -2.0         # no pair: the whole ensemble
    seen = {tuple(sorted(np.asarray(jax().random.permutation(jax().random.PRNGKey(k), 4))[:2]))
            for k in range(40)}
    assert len(seen) == 6  # every pair of four is drawn


def test_the_anchor_weighs_the_normalised_value_against_leaving_the_start():
    q = np.array([[-2.0], [-4.0]], np.float32)    # mean −3, mean |Q| 3: normalised mean −1
    pi = np.array([[0.5, 0.0], [0.0, 0.0]], np.float32)
    start = np.zeros((2, 2), np.float32)          # ‖π − start‖²: 0.25 and 0, mean 0.125
    assert float(anchor_loss(q, pi, start, 2.5)) == pytest.approx(2.5 + 0.125)
    # at the start itself only the value term is left
    assert float(anchor_loss(q, start, start, 1.0)) == pytest.approx(1.0)


def test_a_run_fine_tunes_its_dagger_push_before_the_grasp_learns(tmp_path, monkeypatch):
    """`push_finetune = "ibrl"`: after DAgger's push the bench's IBRL arm runs for
    `finetune_trials` trials from it, and the low level keeps the RL actor."""
    from vgpa_cli.db.store import Store
    from vgpa_cli.methods.imitation import push_arms
    from vgpa_cli.training.methods import run_settings
    from vgpa_cli.training.runner import start_run

    seen = {}
    real = push_arms.fine_tune_push

    def spy(arm, bench, trials):
        seen.update(arm=arm, trials=trials, start=bench.start["actor"])
        model = real(arm, bench, trials)
        seen["tuned"] = {k: v.clone() for k, v in model.actor.state_dict().items()}
        return model

    monkeypatch.setattr(push_arms, "fine_tune_push", spy)
    cfg, world = run_settings("vgpa-ibrl", "smoke", None)
    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    run = store.get_run(start_run(cfg, store, runs_dir=tmp_path / "runs", world=world))
    assert run.status == "FINISHED" and seen["arm"] == "ibrl" and seen["trials"] == 4
    from vgpa_cli.methods.vgpa.build import build_agent

    agent = build_agent(cfg, world)
    agent.load_parts(tmp_path / "runs" / run.name / "checkpoint")
    for k, v in agent.low[0].actor.state_dict().items():
        assert th.equal(v, seen["tuned"][k])


def test_dagger_labels_and_fine_tuning_are_the_same_in_one_process_and_in_two(monkeypatch):
    """DAgger's labelling rollouts and a fine-tuning arm's training trials run in forked
    workers (`evaluation.parallel`): each trial draws its scene and seed from the run's
    generator before the batch and its exploration from its own generator, so one process
    and two give the same labels, the same trials and the same fine-tuned actor, bit for
    bit — and the behaviour's counts (PAES's modes, IBRL's choices) are counted once."""
    import torch as th

    from vgpa_cli.methods.imitation.bc import LabelSet
    from vgpa_cli.methods.imitation.dagger import push_rollout
    from vgpa_cli.methods.imitation.bench import Bench
    from vgpa_cli.methods.imitation.reward_arms import fine_tune_push
    from vgpa_cli.methods.vgpa.build import build_agent
    from vgpa_cli.training.methods import run_settings

    def run(workers):
        monkeypatch.setenv("VGPA_WORKERS", str(workers))  # the updates' threads too
        cfg, world = run_settings("vgpa-ibrl", "smoke", None)
        cfg = cfg.replace(low={"learning_starts": 20})
        agent = build_agent(cfg, world)
        labels = LabelSet()
        env = agent.env.base
        push_rollout(env, env.cfg, agent.train_scenes, 6, np.random.default_rng(0),
                     workers=workers)(None, 1.0, labels)
        bench = Bench(cfg, env.cfg, agent.train_scenes, agent.val_scenes, env,
                      np.random.default_rng(3), log=lambda *_: None, workers=workers,
                      start={"actor": agent.low[0].actor.state_dict(),
                             "labels": labels.arrays()})
        tuned = fine_tune_push("ibrl", bench, 8)
        return (labels.arrays(), tuned.actor.state_dict(), bench.push_steps,
                list(tuned.il_share), dict(tuned.mode_counts))

    one, two = run(1), run(2)
    assert one[0].keys() == two[0].keys() and all(
        np.array_equal(one[0][k], two[0][k]) for k in one[0])
    assert all(th.equal(one[1][k], two[1][k]) for k in one[1])
    assert one[2:] == two[2:] and one[2] > 0 and one[3][1] > 0
