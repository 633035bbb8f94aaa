"""A trained VGPA hierarchy kept as files: a run's checkpoint, or the policy shipped with the
package (`vgpa_cli/data/pretrained/`), and the greedy controller either one makes.

The shipped folder holds a checkpoint's policy files — nothing a robot does not need to act
(no replay buffers, no PAES snapshots, no curriculum pool) — and what a run record knows:

    low_push/low_model.zip, low_grasp/low_model.zip   π_push, π_grasp (SB3's zip format,
                                                      the actor only: no critics, target
                                                      nets or optimisers)
    diol.pt                                           π^H: DIOL's two option-value nets
    config.json                                       the run's resolved TrainConfig
    world.json                                        the WorldConfig it trained in
    meta.json                                         code version, run name and id, method,
                                                      seed, measured figures

`vgpa export --run ID --ship --out DIR` writes one (`vgpa_cli.export.ship`);
`vgpa export --pretrained` exports the shipped one to ONNX, and an evaluation of it needs
only `load_pretrained_controller()`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from vgpa_cli.methods.vgpa.loaders import LOW_FOLDERS, load_hierarchy
from vgpa_cli.policy.controller import HierarchicalController
from vgpa_cli.rl.sb3_adapter import MODEL_FILE
from vgpa_cli.config import WorldConfig
from vgpa_cli.errors import VgpaError
from vgpa_cli.training.config import TrainConfig, config_from_dict

DIOL_FILE = "diol.pt"
"""The file `DIOL.save` writes the option-value nets to (its buffer is not shipped)."""
POLICY_FILES = (*(f"{sub}/{MODEL_FILE}" for sub in LOW_FOLDERS.values()), DIOL_FILE)
"""What acting needs of a checkpoint, relative to the checkpoint folder."""
CONFIG_FILE, WORLD_FILE, META_FILE = "config.json", "world.json", "meta.json"
SHIPPED_FILES = (*POLICY_FILES, CONFIG_FILE, WORLD_FILE, META_FILE)
"""Everything a shipped policy folder holds."""


@dataclass(frozen=True)
class TrainedPolicy:
    """A greedy VGPA hierarchy's files and what it was trained with."""

    folder: Path
    """Holds `POLICY_FILES` (a run's `checkpoint/`, or a shipped folder)."""
    config: dict[str, Any]
    """The run's resolved TrainConfig (option caps, net widths, the method)."""
    world: WorldConfig
    """The world it trained in: the action's limits, the thresholds of Eqs. 8–10."""
    meta: dict[str, Any] = field(default_factory=dict)
    """Where it came from: run name and id, method, seed, code version, measured figures."""
    what: str = "the policy"
    """How error messages name it."""

    @property
    def method(self) -> str:
        return str(self.config.get("method", "vgpa"))

    @property
    def settings(self) -> TrainConfig:
        """The stored config as a `TrainConfig` (of either layout: `training.migrate`)."""
        return config_from_dict(self.config)

    def controller(self) -> HierarchicalController:
        """The greedy hierarchy (π^H asked for the harvest, deterministic actors)."""
        return load_hierarchy(self.folder, self.config, self.method, self.what)

    def missing(self) -> list[str]:
        return [f for f in POLICY_FILES if not (self.folder / f).is_file()]


def pretrained_dir() -> Path:
    """Where the package keeps its shipped policy (it may not exist: see `has_pretrained`)."""
    return Path(str(resources.files("vgpa_cli"))) / "data" / "pretrained"


def has_pretrained(folder: Path | None = None) -> bool:
    folder = Path(folder) if folder is not None else pretrained_dir()
    return all((folder / f).is_file() for f in SHIPPED_FILES)


def load_pretrained(folder: Path | None = None) -> TrainedPolicy:
    """The shipped policy (or one laid out the same way in `folder`); a one-line error when
    it is absent or incomplete."""
    folder = Path(folder) if folder is not None else pretrained_dir()
    missing = [f for f in SHIPPED_FILES if not (folder / f).is_file()]
    if missing:
        where = ("this installation ships no pretrained policy" if not folder.is_dir()
                 else "the shipped pretrained policy is incomplete")
        raise VgpaError(f"{where} ({folder / missing[0]} is missing; `vgpa export --run ID "
                        "--ship --out DIR` makes one from a trained run)")
    config = _read_json(folder / CONFIG_FILE)
    meta = _read_json(folder / META_FILE)
    return TrainedPolicy(folder=folder, config=config,
                         world=WorldConfig.from_dict(_read_json(folder / WORLD_FILE)),
                         meta=meta, what=f"the pretrained policy ({meta.get('run', folder)})")


def load_pretrained_controller(folder: Path | None = None) -> HierarchicalController:
    """The greedy controller of the shipped policy, for `vgpa eval --pretrained`; its world
    is `load_pretrained().world`."""
    return load_pretrained(folder).controller()


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise VgpaError(f"{path}: not a readable JSON file ({e})") from None
    if not isinstance(data, dict):
        raise VgpaError(f"{path}: expected a JSON object")
    return data
