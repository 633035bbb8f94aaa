"""Issue 25: comparing high levels on one low level — a run may take another run's π_push and
π_grasp (`low_level_from`) and train π^H alone over them."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.envs import rewards as R
from vgpa_cli.methods.vgpa.build import build_agent
from vgpa_cli.training.config import preset_config
from vgpa_cli.training.runner import start_run


def test_a_run_trains_its_high_level_over_another_runs_low_level(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    runs = tmp_path / "runs"
    first = store.get_run(start_run(preset_config("smoke", seed=3), store, runs_dir=runs))
    donor = runs / first.name
    cfg = preset_config("smoke", seed=4, start={"from_run": str(donor)}, low={"learns": False},
                        high={"push_initiation": "roi", "initiation_sets": True})
    second = store.get_run(start_run(cfg, store, runs_dir=runs))
    assert second.status == "FINISHED" and second.config["start"]["from_run"] == str(donor)
    # its actors are the donor's, untouched by its own training
    a, b = build_agent(preset_config("smoke", seed=3)), build_agent(preset_config("smoke"))
    a.load_parts(runs / first.name / "checkpoint")
    b.load_parts(runs / second.name / "checkpoint")
    for j in (R.PUSH, R.GRASP):
        for x, y in zip(a.low[j].actor.parameters(), b.low[j].actor.parameters()):
            assert th.equal(x, y)
    assert not all(th.equal(x, y) for x, y in zip(a.high.q1.parameters(),
                                                  b.high.q1.parameters()))


def test_a_low_level_of_another_shape_is_refused(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    runs = tmp_path / "runs"
    first = store.get_run(start_run(preset_config("smoke"), store, runs_dir=runs))
    cfg = preset_config("smoke", start={"from_run": str(runs / first.name)},
                        low={"learns": False, "net": (8, 8)})
    agent = build_agent(cfg)
    with pytest.raises(VgpaError, match="another shape"):
        agent.take_low_level(runs / first.name)
    with pytest.raises(VgpaError, match="no checkpoint"):
        agent.take_low_level(tmp_path / "nowhere")


def test_the_large_margin_loss_on_hand_worked_values():
    from vgpa_cli.methods.vgpa.diol import margin_loss

    q = np.array([[-10.0, -12.0], [-10.0, -9.0], [-10.0, -30.0]])
    option = np.array([0, 0, 1])  # the rule chose push, push, grasp
    avail = np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 1.0]])
    loss = margin_loss(q, option, avail, margin=5.0)
    # row 0: max(−10, −12 + 5) + 10 = 3; row 1: the other option leads, max(−10, −9 + 5)
    # + 10 = 6; row 2: only the grasp is open, −30 + 30 = 0
    assert loss.tolist() == pytest.approx([3.0, 6.0, 0.0])
    assert float(margin_loss(np.array([[-1.0, -20.0]]), np.array([0]), np.ones((1, 2)),
                             5.0)[0]) == 0.0  # leads by more than the margin: nothing to learn


def test_vision_guided_decisions_are_stored_as_the_margins_demonstrations():
    """In a vision-guided episode the first step of each option the rule chose is marked;
    no other row is (so the margin teaches the rule's choices at its decision states only)."""
    import numpy as np

    from vgpa_cli.methods.vgpa.episode import run_episode

    agent = build_agent(preset_config('smoke', high={"margin": 2.0, "returns": 'option'}, curriculum={"enabled": False}))
    assert agent.high.margin == 2.0
    rng = np.random.default_rng(0)
    result = run_episode(agent, agent.train_scenes[2], True, 0.5, rng)
    buf = agent.high.buffer
    rule = sum(o["source"] == "vision" for o in result.options)
    assert rule == len(result.options) >= 1
    assert int(buf.guided[: len(buf)].sum()) == rule
    run_episode(agent, agent.train_scenes[2], False, 0.5, rng)  # π^H's own: none marked
    assert int(buf.guided[: len(buf)].sum()) == rule
