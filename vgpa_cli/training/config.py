"""`TrainConfig`: a training run's settings, in typed parts, its presets and `--config` files.

The parts follow the method's own structure (as `WorldConfig`'s follow the world's):

    run               the training scenes and validation, the loop's sizes, the observer
    low               the low level: DDPG + HER's nets, buffer, updates, the options' caps
    high              the high level: DIOL's nets, targets, initiation sets, ε-greedy
    vision_guidance   Eq. 3's constants (the method `no-vg` does without it)
    paes              Eqs. 4–6's constants (the method `no-paes` explores by plain noise)
    curriculum        the low level's start-state curriculum
    start             how the low level starts when not from scratch (optional): from
                      demonstrations, by imitation of a teacher, fine-tuned by reward, or
                      taken from another run

Whether a run is guided by vision, explores by PAES, or starts its low level from a
teacher is what its method's name says (`training.methods`), never a switch of the config:
a method is one record. A preset is a packaged TOML file of part overrides
(`vgpa_cli/data/presets/`); a `--config` file is the same format (parts as tables, plus a
`[world]` table of `WorldConfig` fields). Unknown fields and wrong types are one-line
`ConfigError`s. A file or stored run written before the parts (flat fields such as
`low_net`) is read through `training.migrate`.

    # run.toml
    [run]
    epochs = 50
    [low]
    net = [256, 256, 256]
    [world.task]
    push_offset = "lateral"
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from vgpa_cli.config import WorldConfig, from_dict
from vgpa_cli.errors import ConfigError


@dataclass(frozen=True)
class RunPart:
    scenarios: str = "scenarios/train"
    """Folder of training scenarios (a folder holding any held-out scene is refused)."""
    n_scenarios: int = 100
    """Use the first this-many scenarios of the folder, spread over the levels."""
    val_scenarios: str | None = field(default=None, metadata={"kind": str})
    """Folder of the validation split (the training curve, PAES's S, EMA(sr_h) of Eq. 3);
    None: the `val` folder beside the training folder, or, for a suite without one, its
    first training scenes (the epoch rows say which)."""
    validation_scenes: int = 12
    """Greedy validation after every epoch on this many fixed scenes of it (interleaved over
    the levels)."""
    observer: str = "noisy"
    """Where the training state's fruit positions come from: `noisy` (perception-calibrated
    noise on the simulator state) or `state` (ground truth)."""
    torch_threads: int = 1
    """torch intra-op threads (the machine has 2 cores shared by everyone)."""
    randomize: str | None = field(default=None, metadata={"kind": str})
    """A domain shift (a name of `vgpa_cli/data/shifts/` or a TOML file) sampled per training
    trial from the trial's seed; None: none."""
    epochs: int = 100
    """M1: training epochs."""
    episodes_per_epoch: int = 50
    """M2: harvest episodes (trials) per epoch."""
    max_steps: int = 200
    """M3: primitive steps per episode (the trial's time limit)."""
    ema_beta: float = 0.7
    """Smoothing of the validation success every loop keeps — EMA(sr_h) of Eq. 3, PAES's S:
    β·old + (1 − β)·new."""


@dataclass(frozen=True)
class LowLevelPart:
    lr: float = 1e-3
    """Adam learning rate of actor and critic."""
    batch_size: int = 256
    """Mini-batch size of a DDPG update."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (transitions)."""
    net: tuple[int, ...] = (64, 64)
    """Hidden widths of actor and critic (ReLU MLPs), one per layer."""
    gamma: float = 0.98
    tau: float = 0.05
    """Soft target update rate."""
    learning_starts: int = 1000
    """Env steps of uniform warm-up before the first update (above the longest option)."""
    update_ratio: float = 0.5
    """DDPG gradient steps per env step, done after each episode (paper line 24)."""
    n_sampled_goal: int = 4
    """HER: relabelled goals per real one (`future` strategy): 80 % relabelled samples."""
    push_cap: int = 60
    """Step cap of one push option execution."""
    grasp_cap: int = 120
    """Step cap of one grasp option execution."""
    gaussian_sigma: float = 0.2
    """Noise scale of plain Gaussian exploration (the method `no-paes`, HAC's and flat's)."""
    demo_batch: int = 128
    """Demonstration transitions in each mini-batch of `batch_size`, when the low level
    learns with a demonstration buffer (`vgpa-demo`; DDPGfD after DAgger)."""
    learns: bool = True
    """Algorithm 1 trains the low level by DDPG + HER after each episode (line 24); false:
    it stays as its start made it (`vgpa-dagger`: its DAgger policies)."""


@dataclass(frozen=True)
class HighLevelPart:
    lr: float = 1e-3
    batch_size: int = 128
    buffer_size: int = 200_000
    """DIOL replay capacity (one transition per primitive step)."""
    net: tuple[int, int] = (64, 64)
    gamma: float = 0.95
    """Values lie in [−1/(1 − γ), 0]."""
    tau: float = 0.05
    update_ratio: float = 0.1
    """DIOL gradient steps per env step, after each episode (paper line 25)."""
    returns: str = "step"
    """DIOL's targets: `step` — the one-step intra-option target; `option` — every step's
    discounted return to the end of its option, bootstrapping where it ended."""
    initiation_sets: bool = False
    """π^H chooses only among the options whose initiation set holds the state
    (`policy.observation.available_options`), in training and evaluation alike."""
    push_initiation: str = "way"
    """With `initiation_sets`, where the push is open: `way` (a perceived obstacle in the
    grasp's way) or `roi` (any perceived obstacle in the ROI: the paper's Sec. III-B)."""
    margin: float = 0.0
    """DQfD's large-margin loss on the vision-guided episodes' decisions (0: none)."""
    epsilon: tuple[float, float] = (0.5, 0.05)
    """ε-greedy: from the first to the second value, linearly over epochs."""
    separate_goal_prob: float = 0.2
    """Probability of sampling g^H = (1,0) instead of (0,1) when an obstacle is in the ROI."""


@dataclass(frozen=True)
class VisionGuidancePart:
    alpha_max: float = 0.7
    alpha_min: float = 0.1
    k: float = 0.3
    """Steepness of the logistic decay over epochs."""
    tau0: float = 12.0
    """The epoch at the decay's inflection point."""
    lam: float = 1.0
    """λ: how strongly high-level success cuts the guided share."""


@dataclass(frozen=True)
class PaesPart:
    c_alpha: float = 0.3
    c_sigma: float = 0.3
    c_g: float = 0.5
    gamma_min: float = 0.0
    gamma_max: float = 0.3
    kappa: float = 0.5
    """The guided branch's noise is N(0, (κσ_j)²)."""
    mastery: float = 0.8
    """A stage is mastered when its smoothed success S reaches this."""
    guide: str = "best"
    """What guides a stage in Eq. 4's γ branch: `best` (its own policy at its last peak),
    `other` (the highest mastered other option's policy), `none`."""


@dataclass(frozen=True)
class CurriculumPart:
    enabled: bool = True
    """A share of training episodes begin where an option really begins (never in
    validation or evaluation)."""
    share: float = 0.4
    push: float = 0.5
    """Of the curriculum's starts, the push's share (the rest the grasp's)."""
    midpush: float = 0.0
    """Of the push's starts, the share from where an earlier push got furthest."""


@dataclass(frozen=True)
class DemonstrationsPart:
    """`vgpa-demo`: a demonstration buffer in every batch, a Q-filtered BC loss."""

    file: str | None = field(default=None, metadata={"kind": str})
    """A `vgpa demos` file; None: recorded at the run's start from the oracle and the
    scripted push on its own training scenes."""


@dataclass(frozen=True)
class ImitationPart:
    """DAgger before Algorithm 1: π_push, then π_grasp after it, from a teacher."""

    teacher: str = "scripted"
    """`scripted` (the reactive tuned push) or `privileged` (per trial, the push the plan
    search in the trial's world finds; at training only)."""
    iterations: int = 40
    """DAgger iterations of the push (the grasp's: half as many)."""
    trials: int = 60
    """Trials rolled out per iteration."""
    epochs: int = 4
    """Behaviour-cloning epochs over the aggregated labels after each iteration."""
    final_epochs: int = 60
    """Epochs of the final fit on all labels (learning rate annealed)."""
    dense_weight: float = 1.0
    """DAgger's rollouts (the push's and the grasp's) draw a dense training scene this many
    times as often as a slight or moderate one (1: every scene alike): more labels where
    the imitation errs (issue 37)."""


@dataclass(frozen=True)
class FinetunePart:
    """After DAgger's push, a fine-tuning by reward anchored to it (the push bench's arms)."""

    arm: str = "ibrl"
    """`ibrl`, `rlpd` or `ibrl-rlpd`; the RL actor is what the low level keeps."""
    trials: int = 2500


@dataclass(frozen=True)
class StartPart:
    """How the low level starts when not from scratch (each method's own: its name says)."""

    demonstrations: DemonstrationsPart | None = field(
        default=None, metadata={"part": DemonstrationsPart})
    imitation: ImitationPart | None = field(default=None, metadata={"part": ImitationPart})
    finetune: FinetunePart | None = field(default=None, metadata={"part": FinetunePart})
    from_run: str | None = field(default=None, metadata={"kind": str})
    """A run folder whose last checkpoint's π_push and π_grasp this run takes instead of
    its own start (with `low.learns = false`, π^H alone learns over them)."""
    critic_pretrain_steps: int = 2000
    """Policy-evaluation steps of each critic on the expert's transitions before a low
    level started by imitation goes on learning."""


PARTS = ("run", "low", "high", "vision_guidance", "paes", "curriculum", "start")


@dataclass(frozen=True)
class TrainConfig:
    method: str = "vgpa"
    """The method (`training.methods`): its loop, and what its name stands for."""
    preset: str = "default"
    """The preset this config started from (smoke, default, paper)."""
    seed: int = 0
    """Seed of everything: Python, NumPy, torch, the env's `np_random`."""
    run: RunPart = field(default_factory=RunPart)
    low: LowLevelPart = field(default_factory=LowLevelPart)
    high: HighLevelPart = field(default_factory=HighLevelPart)
    vision_guidance: VisionGuidancePart = field(default_factory=VisionGuidancePart)
    paes: PaesPart = field(default_factory=PaesPart)
    curriculum: CurriculumPart = field(default_factory=CurriculumPart)
    start: StartPart | None = field(default=None, metadata={"part": StartPart})

    def __post_init__(self) -> None:
        from vgpa_cli.training.checks import check_config

        check_config(self)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with `changes`: top-level fields, or a part by a dict of its fields
        (`cfg.replace(low={"net": (32, 32)}, seed=1)`)."""
        data = self.to_dict()
        for key, value in changes.items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key] = _merged(data[key], value)
            elif dataclasses.is_dataclass(value):
                data[key] = dataclasses.asdict(value)
            else:
                data[key] = value
        return config_from_dict(data)


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) \
            else v
    return out


PRESETS = ("smoke", "default", "paper")
"""`smoke` (seconds: what the tests run), `default` (the 2-core benchmark), `paper` (the
paper's Sec. IV-A budget): `vgpa_cli/data/presets/<name>.toml`."""


def preset_path(name: str) -> Path:
    return Path(str(resources.files("vgpa_cli"))) / "data" / "presets" / f"{name}.toml"


def preset_overrides(name: str) -> dict[str, Any]:
    """The preset's part overrides (its TOML file's tables)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' ({', '.join(PRESETS)})")
    return tomllib.loads(preset_path(name).read_text(encoding="utf-8"))


def preset_config(preset: str, **overrides: Any) -> TrainConfig:
    """The config of `preset` with `overrides` on top (top-level fields, or parts as dicts
    of their fields). A preset's budgets for a part of `start` apply only where the config
    has that part."""
    data = preset_overrides(preset)
    budgets = data.pop("start", {})
    out = _merged({"preset": preset, **data},
                  {k: v for k, v in overrides.items() if k != "start"})
    own = overrides.get("start")
    if isinstance(own, dict):  # the preset's budgets of the parts the config has
        out["start"] = _merged({k: v for k, v in budgets.items()
                                if not isinstance(v, dict) or k in own}, own)
    return config_from_dict(out)


@dataclass(frozen=True)
class ConfigFile:
    """What `--config` gives: TrainConfig settings as parts, and the `[world]` table's
    WorldConfig fields (both partial: the preset's and the world's defaults fill the rest).
    `claims` holds what a file written before the parts said of the method's identity
    (`vision_guidance = false`, …), for `training.methods` to check against the name."""

    train: dict[str, Any] = dataclasses.field(default_factory=dict)
    world: dict[str, Any] = dataclasses.field(default_factory=dict)
    claims: dict[str, Any] = dataclasses.field(default_factory=dict)


def read_config(source: str | Path | None) -> ConfigFile:
    """A JSON or TOML file of TrainConfig settings (or inline JSON text starting with `{`):
    parts as tables (`[low]`), top-level `method`, `preset`, `seed`, and a `[world]` table of
    WorldConfig fields, checked here (unknown fields and wrong types are one-line errors).
    A file of the flat fields written before the parts still reads (`training.migrate`)."""
    from vgpa_cli.training.migrate import is_flat, migrate

    if source is None:
        return ConfigFile()
    text, where, toml = _config_text(source)
    try:
        data = tomllib.loads(text) if toml else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"config {where}: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config {where}: expected a table of fields")
    world = data.pop("world", {})
    train = data.pop("train", None)
    if train is not None and data:
        raise ConfigError(f"config {where}: fields outside [train] and [world]: "
                          + ", ".join(sorted(data)))
    train = data if train is None else train
    if not isinstance(train, dict) or not isinstance(world, dict):
        raise ConfigError(f"config {where}: [train] and [world] must be tables of fields")
    claims: dict[str, Any] = {}
    if is_flat(train):
        train, claims = migrate(train, where)
    _check_shape(train, where)
    resolve_world(world)  # fail now, with the field's name, not when the run starts
    return ConfigFile(train=train, world=world, claims=claims)


def _check_shape(train: dict[str, Any], where: str) -> None:
    """Fail now on a misspelt part or field, naming it, rather than when the run starts."""
    for key, value in train.items():
        if key in PARTS and not isinstance(value, dict):
            raise ConfigError(f"config {where}: [{key}] must be a table of fields")
    try:
        config_from_dict({k: v for k, v in train.items() if k != "start"})
        if isinstance(train.get("start"), dict):
            from_dict(StartPart, train["start"], "start")
    except ConfigError as e:
        raise ConfigError(f"config {where}: {str(e).removeprefix('config: ')}") from None


def _config_text(source: str | Path) -> tuple[str, str, bool]:
    """(text, how to name it in an error, is TOML) of a config path or inline JSON."""
    if isinstance(source, str) and source.lstrip().startswith("{"):
        return source, "(inline JSON)", False
    path = Path(source)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    return path.read_text(encoding="utf-8"), str(path), path.suffix.lower() == ".toml"


def resolve_world(world: dict[str, Any] | None) -> WorldConfig:
    """The WorldConfig of a `[world]` table (or of a stored run; None: the defaults)."""
    return from_dict(WorldConfig, dict(world or {}), "world")


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a stored (resolved) config: the parts, or a run stored before them (its flat
    fields, `training.migrate`)."""
    from vgpa_cli.training.migrate import is_flat, migrate

    if is_flat(data):
        data, _ = migrate(data, "stored config")
    return from_dict(TrainConfig, _jsonable(data))


def _jsonable(data: Any) -> Any:
    """Tuples as lists, as they come from JSON, so `from_dict` checks them alike."""
    if isinstance(data, dict):
        return {k: _jsonable(v) for k, v in data.items()}
    if isinstance(data, tuple):
        return [_jsonable(v) for v in data]
    return data
