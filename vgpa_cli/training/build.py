"""What every method's run trains on, built from its `TrainConfig` and `WorldConfig`: the
training scenes (never of the held-out split), the validation scenes, and the harvest env
(and the option env over it) in the run's world with its training observer."""

from __future__ import annotations

import warnings
from pathlib import Path

from vgpa_cli.config import WorldConfig
from vgpa_cli.envs import observers
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.envs.options import OptionEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS, Scenario
from vgpa_cli.suites import check_training_suite, scene_hash
from vgpa_cli.training.config import TrainConfig


def make_training_observer(name: str):
    """`noisy` (the perception-calibrated noise model) when this build has one fitted, else
    ground truth (with a warning: the run then trains on exact state); `state` is ground
    truth."""
    factory = getattr(observers, "make_observer", None)
    if factory is None or name == "state":
        return observers.GroundTruth()
    try:
        return factory(name)
    except VgpaError as e:
        warnings.warn(f"observer '{name}' unavailable ({e}); training on ground truth",
                      stacklevel=2)
        return observers.GroundTruth()


def pick_scenarios(folder: str | Path, n: int) -> list[Scenario]:
    """The first `n` scenarios of `folder`, interleaved over the levels (slight, moderate,
    dense, slight, …) so a small `n` still covers every level. A folder holding any held-out
    scene (by label or by content) is refused: training never sees the test suite."""
    suite = load_suite(Path(folder))
    if not suite:
        raise VgpaError(f"no scenarios in {folder}")
    check_training_suite(suite, folder)
    by_level = {lvl: [s for s in suite if s.level == lvl] for lvl in LEVELS}
    mixed: list[Scenario] = []
    for k in range(max(len(v) for v in by_level.values())):
        mixed += [by_level[lvl][k] for lvl in LEVELS if k < len(by_level[lvl])]
    return mixed[:n]


def validation_scenarios(cfg: TrainConfig, train: list[Scenario]) -> tuple[list[Scenario], str]:
    """The run's validation scenes and where they come from (`run.val_scenarios`):
    the first `run.validation_scenes` of the validation split, interleaved over the levels, or
    of the training scenes for a suite without a split. A validation split that shares a
    scene with the training scenes is refused."""
    folder = Path(cfg.run.val_scenarios) if cfg.run.val_scenarios else Path(cfg.run.scenarios).parent / "val"
    if not cfg.run.val_scenarios and not folder.is_dir():
        return train[: cfg.run.validation_scenes], "train"
    val = pick_scenarios(folder, cfg.run.validation_scenes)
    shared = {scene_hash(s) for s in val} & {scene_hash(s) for s in train}
    if shared:
        raise VgpaError(f"{folder}: the validation split shares {len(shared)} scenes with "
                        f"the training scenes ({cfg.run.scenarios}); they must be disjoint")
    return val, str(folder)


def make_harvest_env(cfg: TrainConfig, scenes: list[Scenario], world: WorldConfig | None,
                     observer=None) -> StrawberryHarvestEnv:
    """The harvest env a run trains in: its scenes, its world, its training observer, its
    trial length, and its domain randomisation (`cfg.run.randomize`, drawn per trial from the
    trial's reset seed)."""
    return StrawberryHarvestEnv(scenarios=scenes, world_config=world or WorldConfig(),
                                observer=observer or make_training_observer(cfg.run.observer),
                                max_steps=cfg.run.max_steps, shift=cfg.run.randomize or None)


def make_option_env(cfg: TrainConfig, scenes: list[Scenario], observer=None,
                    world: WorldConfig | None = None) -> OptionEnv:
    return OptionEnv(make_harvest_env(cfg, scenes, world, observer), push_cap=cfg.low.push_cap,
                     grasp_cap=cfg.low.grasp_cap)
