"""Issue 25: comparing high levels on one low level — a run may take another run's π_push and
π_grasp (`low_level_from`) and train π^H alone over them."""

from __future__ import annotations

import pytest
import torch as th

from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.envs import rewards as R
from vgpa_cli.training.build import build_agent
from vgpa_cli.training.config import preset_config
from vgpa_cli.training.runner import start_run


def test_a_run_trains_its_high_level_over_another_runs_low_level(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'v.db'}")
    runs = tmp_path / "runs"
    first = store.get_run(start_run(preset_config("smoke", seed=3), store, runs_dir=runs))
    donor = runs / first.name
    cfg = preset_config("smoke", seed=4, low_level_from=str(donor), low_updates=False,
                        push_initiation="roi", initiation_sets=True)
    second = store.get_run(start_run(cfg, store, runs_dir=runs))
    assert second.status == "FINISHED" and second.config["low_level_from"] == str(donor)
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
    cfg = preset_config("smoke", low_level_from=str(runs / first.name), low_updates=False,
                        low_net=(8, 8))
    agent = build_agent(cfg)
    with pytest.raises(VgpaError, match="another shape"):
        agent.take_low_level(runs / first.name)
    with pytest.raises(VgpaError, match="no checkpoint"):
        agent.take_low_level(tmp_path / "nowhere")
