"""VGPA's trained hierarchy from its files: a run's checkpoint or shipped weights, as the greedy
controller (`policy.controller.HierarchicalController`) for `vgpa eval --run`, export and
shipping — both actors (SB3 zips, read through the one adapter) and DIOL's nets, no replay
data, no env of its own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vgpa_cli.errors import VgpaError
from vgpa_cli.methods.vgpa.diol import DIOL
from vgpa_cli.rl.ddpg import PaesDDPG
from vgpa_cli.policy.controller import HierarchicalController
from vgpa_cli.policy.observation import GRASP, HIGH_OBS_DIM, PUSH
from vgpa_cli.rl.sb3_adapter import MODEL_FILE, load_actor
from vgpa_cli.training.config import config_from_dict

LOW_FOLDERS = {PUSH: "low_push", GRASP: "low_grasp"}
"""Where a checkpoint keeps each option's low-level policy (`sb3_adapter.save_model` files)."""


def load_vgpa_controller(record: Any) -> HierarchicalController:
    """The greedy VGPA hierarchy of a run's last epoch-end checkpoint (also its no-vg /
    no-paes ablations), for `vgpa eval --run RUN_ID`: both actors and DIOL's nets, no replay
    data, no env of its own."""
    return load_hierarchy(Path(record.run_dir) / "checkpoint", record.config, record.method,
                          f"run {record.id}")


def load_greedy_diol(folder: Path, cfg: dict) -> DIOL:
    """π^H's option-value nets saved in `folder` (`diol.pt`, full or policy-only), without
    its replay buffer: for acting, exporting or shipping."""
    high_level = config_from_dict(cfg).high
    high = DIOL(HIGH_OBS_DIM, hidden=tuple(high_level.net), gamma=high_level.gamma,
                buffer_size=1)
    high.load(Path(folder), with_buffer=False)
    return high


def load_hierarchy(folder: Path, cfg: dict, name: str, what: str) -> HierarchicalController:
    """The greedy hierarchy saved in `folder` (a checkpoint, or shipped weights) with its
    config `cfg`."""
    paths = {o: Path(folder) / sub / MODEL_FILE for o, sub in LOW_FOLDERS.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise VgpaError(f"{what} has no trained policy in {folder} (missing {missing[0]}: no "
                        "epoch finished, or a run of an older layout)")
    actors = {o: load_actor(PaesDDPG, p).actor_action  # type: ignore[attr-defined]
              for o, p in paths.items()}
    high = load_greedy_diol(folder, cfg)
    settings = config_from_dict(cfg)
    caps = {PUSH: settings.low.push_cap, GRASP: settings.low.grasp_cap}
    return HierarchicalController(high=high, actors=actors, caps=caps, name=name,
                                  initiation_sets=settings.high.initiation_sets,
                                  push_open=settings.high.push_initiation)
