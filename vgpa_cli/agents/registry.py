"""Trained policies by run: `controller_for_run(run_record)` for `vgpa eval --run RUN_ID`.

A run's folder holds its last epoch-end checkpoint; the controller is rebuilt from the run's
stored config and that checkpoint, with no env of its own to train in. Other methods (hac,
flat) register their loaders in `LOADERS` under their method names.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from vgpa_cli.errors import VgpaError

CHECKPOINT = "checkpoint"


def load_vgpa_controller(record: Any):
    """The greedy VGPA hierarchy of a run (also its no-vg / no-paes ablations)."""
    from stable_baselines3.common.buffers import DictReplayBuffer

    from vgpa_cli.agents.controller import HierarchicalController
    from vgpa_cli.agents.diol import DIOL
    from vgpa_cli.agents.low_level import HIGH_OBS_DIM
    from vgpa_cli.agents.paes import PaesDDPG
    from vgpa_cli.envs import rewards as R

    cfg = record.config
    folder = Path(record.run_dir) / CHECKPOINT
    if not (folder / "low_model.zip").is_file():
        raise VgpaError(f"run {record.id} has no checkpoint in {folder} (no epoch finished)")
    # no env and a one-slot plain buffer: evaluation needs the actor, not HER's 1e6 slots
    low = PaesDDPG.load(folder / "low_model.zip", device="cpu", custom_objects={
        "buffer_size": 1, "replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}})
    high = DIOL(HIGH_OBS_DIM, hidden=tuple(cfg["high_net"]), gamma=cfg["high_gamma"],
                buffer_size=1)
    high.load(folder, with_buffer=False)
    caps = {R.PUSH: int(cfg["push_cap"]), R.GRASP: int(cfg["grasp_cap"])}
    return HierarchicalController(high=high, actor=low.actor_action, caps=caps,
                                  name=record.method)


LOADERS: dict[str, Callable[[Any], Any]] = {
    "vgpa": load_vgpa_controller,
    "no-vg": load_vgpa_controller,
    "no-paes": load_vgpa_controller,
}


def _load_hac(record: Any):
    from vgpa_cli.agents.hac import load_hac_controller
    return load_hac_controller(record)


def _load_flat(record: Any):
    from vgpa_cli.agents.flat import load_flat_controller
    return load_flat_controller(record)


LOADERS.update({"hac": _load_hac, "flat": _load_flat})  # issue 6's baselines


def controller_for_run(record: Any):
    """The evaluation `Controller` of a trained run (a `RunRecord`)."""
    loader = LOADERS.get(record.method)
    if loader is None:
        raise VgpaError(f"run {record.id}: no evaluation loader for method '{record.method}'")
    return loader(record)
