"""`TrainConfig`: every knob of a training run, its presets, and `--config FILE` overrides.

One frozen dataclass with a docstring under each field (CleanRL's habit). A preset is a set
of overrides of the defaults; a JSON or TOML file overrides a preset field by field (unknown
fields and wrong types are one-line `ConfigError`s, through `vgpa_cli.config.from_dict`).

The same file may carry a `[world]` table: `WorldConfig` fields for the run's simulated
world (e.g. `[world.task]` `push_offset = "lateral"`), the defaults elsewhere. Both resolved
configs are stored with the run, so a run can be rebuilt, resumed and evaluated exactly.

    # run.toml                         # or inline: --config '{"paes": false}'
    [train]
    epochs = 50
    [world.task]
    push_offset = "lateral"
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vgpa_cli.config import WorldConfig, from_dict
from vgpa_cli.errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    method: str = "vgpa"
    """Method name (the key of `training.methods.METHODS`, which also fixes the switches the
    name stands for: the ablations flip `vision_guidance`/`paes`)."""
    preset: str = "default"
    """The preset this config started from (smoke, default, paper)."""
    seed: int = 0
    """Seed of everything: Python, NumPy, torch, the env's `np_random`."""
    scenarios: str = "scenarios/train"
    """Folder of training scenarios (a folder holding any scenario of the held-out test
    split is refused: training never sees the test suite)."""
    n_scenarios: int = 100
    """Use the first this-many scenarios of the folder, spread over the levels."""
    observer: str = "noisy"
    """Where the training state's fruit positions come from: `noisy` (perception-calibrated
    noise on the simulator state) or `state` (ground truth)."""
    torch_threads: int = 1
    """torch intra-op threads (the machine has 2 cores shared by everyone)."""

    # -- Algorithm 1 loop sizes
    epochs: int = 100
    """M1: training epochs."""
    episodes_per_epoch: int = 50
    """M2: harvest episodes (trials) per epoch."""
    max_steps: int = 200
    """M3: primitive steps per episode (the trial's time limit)."""
    validation_scenes: int = 12
    """Greedy validation after every epoch on this many fixed scenes of the validation split
    (interleaved over the levels)."""
    val_scenarios: str = ""
    """Folder of the validation split (the training curve, PAES's S, EMA(sr_h) of Eq. 3):
    empty — the `val` folder beside the training folder (`scenarios/train` →
    `scenarios/val`), or, for a suite without one, its first training scenes (as before the
    split existed; the epoch rows say which). Held-out scenes are refused by content."""

    # -- low level: DDPG + HER (stable-baselines3)
    low_lr: float = 1e-3
    """Adam learning rate of actor and critic."""
    low_batch_size: int = 256
    """Mini-batch size of a DDPG update."""
    low_buffer_size: int = 1_000_000
    """Replay buffer capacity (transitions)."""
    low_net: tuple[int, ...] = (64, 64)
    """Hidden widths of actor and critic (ReLU MLPs), one per layer."""
    low_gamma: float = 0.98
    """Discount of the low level."""
    low_tau: float = 0.05
    """Soft target update rate of the low level."""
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

    # -- high level: DIOL
    high_lr: float = 1e-3
    """Adam learning rate of the two option-value nets."""
    high_batch_size: int = 128
    """Mini-batch size of a DIOL update."""
    high_buffer_size: int = 200_000
    """DIOL replay capacity (one transition per primitive step)."""
    high_net: tuple[int, int] = (64, 64)
    """Hidden widths of the option-value nets."""
    high_gamma: float = 0.95
    """Discount of the high level; values lie in [−1/(1 − γ), 0]."""
    high_tau: float = 0.05
    """Soft target update rate of DIOL."""
    high_update_ratio: float = 0.1
    """DIOL gradient steps per env step, after each episode (paper line 25)."""
    high_returns: str = "step"
    """DIOL's targets: `step` — the one-step intra-option target of the universal option
    framework (every primitive step bootstraps from the next); `option` — every step's
    discounted return to the end of its option, bootstrapping where the option ended
    (`methods.vgpa.diol`): a long push's value reaches its first state in one backup."""
    initiation_sets: bool = False
    """π^H chooses only among the options whose initiation set holds the state
    (`envs.harvest_env.available_options`): the push needs a perceived obstacle in the
    grasp's way, the grasp is always open — in training (ε-greedy, DIOL's re-choice targets)
    and evaluation alike. False: both options everywhere (the paper's)."""
    push_initiation: str = "way"
    """With `initiation_sets`, where the push is open: `way` — a perceived obstacle in the
    grasp's way (`obstacles_in_way`: the vision-guided rule's own trigger, so π^H's choice
    is the rule's wherever it has one); `roi` — any perceived obstacle in the ROI (the
    paper's Sec. III-B: π^H then learns which obstacles are worth pushing; a push with none
    in the way handles the ROI obstacle nearest the axis)."""
    high_margin: float = 0.0
    """DQfD's large-margin loss (Hester et al. 2018) on the vision-guided episodes'
    decisions: DIOL learns the rule's option to lead every other open one by this margin
    (in the option values' units, steps of reward), while TD learning goes on — π^H starts
    as the rule and leaves it where the values say; 0: none (the paper's)."""
    epsilon: tuple[float, float] = (0.5, 0.05)
    """ε-greedy of the high level: from the first to the second value, linearly over epochs."""
    separate_goal_prob: float = 0.2
    """Probability of sampling g^H = (1,0) (obstacles separated) instead of (0,1) (harvest),
    when the scene starts with an obstacle in the ROI."""

    # -- vision guidance (Eq. 3)
    vision_guidance: bool = True
    """Take D episodes per epoch's options from the vision-guided module (`no-vg`: False)."""
    vg_alpha_max: float = 0.7
    """α_max: upper bound of the guided share."""
    vg_alpha_min: float = 0.1
    """α_min: lower bound of the guided share."""
    vg_k: float = 0.3
    """k: steepness of the logistic decay over epochs."""
    vg_tau0: float = 12.0
    """τ0: the epoch at the decay's inflection point."""
    vg_lambda: float = 1.0
    """λ: how strongly high-level success cuts the guided share."""
    ema_beta: float = 0.7
    """Smoothing of EMA(sr_h) and of PAES's per-stage success S: β·old + (1 − β)·new."""

    # -- PAES (Eqs. 4–6)
    paes: bool = True
    """PAES behaviour policy (`no-paes`: False, the policy plus N(0, plain_sigma²))."""
    c_alpha: float = 0.3
    """c_α: upper bound of the uniform-action probability α_j."""
    c_sigma: float = 0.3
    """c_σ: upper bound of the Gaussian noise scale σ_j (actions in [−1, 1])."""
    c_g: float = 0.5
    """c_g: gain of the guiding probability on the success gap."""
    gamma_min: float = 0.0
    """γ_min: lower bound of the guiding probability (once a stage is mastered)."""
    gamma_max: float = 0.3
    """γ_max: upper bound of the guiding probability."""
    kappa: float = 0.5
    """κ: the guided branch's noise is N(0, (κσ_j)²)."""
    mastery: float = 0.8
    """A stage is mastered when its smoothed success S reaches this."""
    paes_guide: str = "best"
    """What guides a stage in Eq. 4's γ branch, with one policy per option (`methods.vgpa.paes`):
    `best` — the stage's own policy as it was at its last peak of S, once that peak reached
    `mastery`; `other` — the highest mastered other option's policy asked for this stage's
    goal (the paper's words read literally); `none`."""

    # -- start-state curriculum (DESIGN §5, `methods.vgpa.curriculum`)
    curriculum: bool = True
    """A share of training episodes begin where the grasp really begins: a world recorded
    after a push reached its sub-goal, or the cup beneath the target (widening with the
    grasp's success). Never in validation or evaluation."""
    curriculum_share: float = 0.4
    """That share of training episodes (with `curriculum`)."""
    curriculum_push: float = 0.5
    """Of the curriculum's starts, this share is the push's (`pre-push`), the rest the
    grasp's."""
    curriculum_midpush: float = 0.0
    """Of the push's curriculum starts, this share begins where an earlier push had got its
    obstacle furthest (`mid-push`, once any is recorded); 0: none."""

    # -- demonstrations: the `vgpa-demo` extension (`methods.imitation.demo`; never `vgpa`)
    demo: bool = False
    """Learn the low level also from demonstrations (a demo buffer in every batch, a
    Q-filtered behaviour-cloning loss): the method `vgpa-demo`."""
    demo_file: str = ""
    """A `vgpa demos` file; empty: recorded at the run's start from the oracle and the
    scripted push on the run's own training scenes (3 trials each, successful trials only)
    into the run's folder."""
    demo_batch: int = 128
    """Demonstration transitions in each mini-batch of `low_batch_size`."""

    # -- imitation: the `vgpa-dagger` method (`methods.imitation.dagger`; never `vgpa`)
    imitation: str = ""
    """`dagger`: before Algorithm 1, π_push and then π_grasp are learnt by DAgger against the
    reactive scripted push and swallow (`teachers.experts`) on the run's training scenes — the
    method `vgpa-dagger`; empty: none."""
    teacher: str = "scripted"
    """The expert DAgger's push labels come from: `scripted` — the reactive tuned push;
    `privileged` — per trial, the member of the push family that a search in the trial's
    world finds harvesting (learning by cheating: `teachers.privileged`), carried out by the
    reactive push with its parameters. At training only; the student reads perception."""
    dagger_iterations: int = 40
    """DAgger iterations of the push (the grasp's: half as many); 40 is what `vgpa-dagger`'s
    row trained with."""
    dagger_trials: int = 60
    """Trials rolled out per DAgger iteration."""
    dagger_epochs: int = 4
    """Behaviour-cloning epochs over the aggregated labels after each iteration."""
    dagger_final_epochs: int = 60
    """Epochs of the final fit on all labels (learning rate annealed)."""
    low_updates: bool = True
    """Algorithm 1 trains the low level by DDPG + HER after each episode (line 24); false
    keeps it as initialised (`vgpa-dagger`: its DAgger policies). An imitation-started low
    level that goes on training keeps the expert's own transitions in every batch with the
    Q-filtered BC loss (DDPGfD: `methods.imitation.demo`), its critics first pretrained on them."""
    push_finetune: str = ""
    """After DAgger's push, fine-tune it by reward before the grasp learns after it: `ibrl`,
    `rlpd` or `ibrl-rlpd` (`methods.imitation.finetune`, the push bench's arms, `finetune_trials`
    trials under the vision-guided schedule, anchored to the DAgger start); the RL actor is
    what the low level keeps. Empty: none."""
    finetune_trials: int = 2500
    """Training trials of the push's fine-tuning (the push bench's 15 minutes gave IBRL
    2,653)."""
    low_level_from: str = ""
    """A run folder (`runs/<run name>`) whose last checkpoint's π_push and π_grasp this run
    takes instead of learning its own (no DAgger phase); with `low_updates = false` they stay
    as they are, so Algorithm 1 trains π^H alone over that low level — the way to compare
    high levels (initiation sets, targets) on one low level. The stored config names it."""
    critic_pretrain_steps: int = 2000
    """Policy-evaluation steps of each critic on the expert's transitions before fine-tuning
    (an imitation-started run with `low_updates`)."""

    # -- domain randomisation (issue 15)
    randomize: str = ""
    """A domain shift (a name of `vgpa_cli/data/shifts/` or a TOML file) sampled per training
    trial from the trial's seed, as `vgpa eval --shift` samples it per test trial; empty:
    none."""
    plain_sigma: float = 0.2
    """Noise scale of plain Gaussian exploration (`no-paes`)."""

    def __post_init__(self) -> None:
        checks = [
            (self.epochs >= 1, "epochs must be ≥ 1"),
            (self.episodes_per_epoch >= 1, "episodes_per_epoch must be ≥ 1"),
            (self.max_steps >= 1, "max_steps must be ≥ 1"),
            (self.n_scenarios >= 1, "n_scenarios must be ≥ 1"),
            (self.validation_scenes >= 1, "validation_scenes must be ≥ 1"),
            (self.low_batch_size >= 1 and self.high_batch_size >= 1, "batch sizes must be ≥ 1"),
            (self.update_ratio >= 0 and self.high_update_ratio >= 0,
             "update ratios must be ≥ 0"),
            (0 < self.low_gamma < 1 and 0 < self.high_gamma < 1, "gammas must lie in (0, 1)"),
            (0 <= self.ema_beta < 1, "ema_beta must lie in [0, 1)"),
            (0 <= self.vg_alpha_min <= self.vg_alpha_max <= 1,
             "need 0 ≤ vg_alpha_min ≤ vg_alpha_max ≤ 1"),
            (0 < self.c_alpha <= 1 and 0 < self.c_sigma <= 1, "c_alpha, c_sigma must lie in (0, 1]"),
            (0 <= self.gamma_min <= self.gamma_max <= 1, "need 0 ≤ gamma_min ≤ gamma_max ≤ 1"),
            (0 <= self.separate_goal_prob <= 1, "separate_goal_prob must lie in [0, 1]"),
            (self.observer in ("noisy", "state"), "observer must be 'noisy' or 'state'"),
            (self.push_cap >= 1 and self.grasp_cap >= 1, "option caps must be ≥ 1"),
            (self.torch_threads >= 1, "torch_threads must be ≥ 1"),
            (self.paes_guide in ("best", "other", "none"),
             "paes_guide must be 'best', 'other' or 'none'"),
            (0 <= self.curriculum_share <= 1, "curriculum_share must lie in [0, 1]"),
            (0 <= self.curriculum_push <= 1, "curriculum_push must lie in [0, 1]"),
            (0 <= self.curriculum_midpush <= 1, "curriculum_midpush must lie in [0, 1]"),
            (1 <= self.demo_batch < self.low_batch_size,
             "demo_batch must lie in [1, low_batch_size)"),
            (self.imitation in ("", "dagger"), "imitation must be '' or 'dagger'"),
            (self.push_initiation in ("way", "roi"), "push_initiation must be 'way' or 'roi'"),
            (self.high_margin >= 0, "high_margin must be ≥ 0"),
            (self.push_finetune in ("", "ibrl", "rlpd", "ibrl-rlpd"),
             "push_finetune must be '', 'ibrl', 'rlpd' or 'ibrl-rlpd'"),
            (self.finetune_trials >= 1, "finetune_trials must be ≥ 1"),
            (self.teacher in ("scripted", "privileged"),
             "teacher must be 'scripted' or 'privileged'"),
            (self.high_returns in ("step", "option"), "high_returns must be 'step' or 'option'"),
            (self.dagger_iterations >= 1 and self.dagger_trials >= 1
             and self.dagger_epochs >= 1 and self.dagger_final_epochs >= 0,
             "dagger_iterations, dagger_trials, dagger_epochs must be ≥ 1 "
             "(dagger_final_epochs ≥ 0)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"config: {message}")
        if self.randomize:
            from vgpa_cli.sim.shift import load_shift

            load_shift(self.randomize)  # a bad name or file: one line now, not mid-run

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)


#: overrides of the defaults per preset
PRESETS: dict[str, dict[str, Any]] = {
    # seconds: what the tests run
    "smoke": dict(epochs=2, episodes_per_epoch=3, max_steps=30, n_scenarios=6,
                  validation_scenes=2, low_batch_size=32, low_buffer_size=5_000,
                  low_net=(32, 32), learning_starts=40, push_cap=15, grasp_cap=20,
                  high_batch_size=16, high_buffer_size=5_000, high_net=(16, 16),
                  vg_tau0=1.0, demo_batch=8, dagger_iterations=2, dagger_trials=3,
                  dagger_epochs=1, dagger_final_epochs=2, finetune_trials=4),
    # what the benchmark runs on this 2-core machine (≤ 45 min)
    "default": {},
    # the paper's Sec. IV-A numbers
    "paper": dict(epochs=300, episodes_per_epoch=100, max_steps=200, n_scenarios=100,
                  low_lr=1e-3, low_batch_size=256, low_buffer_size=1_000_000,
                  low_net=(256, 256), high_net=(256, 256), update_ratio=1.0,
                  validation_scenes=30, vg_tau0=60.0, vg_k=0.05),
}


def preset_config(preset: str, **overrides: Any) -> TrainConfig:
    """The config of `preset` with `overrides` (field=value) on top."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset '{preset}' ({', '.join(PRESETS)})")
    data = {**PRESETS[preset], "preset": preset, **overrides}
    return from_dict(TrainConfig, _jsonable(data))


@dataclass(frozen=True)
class ConfigFile:
    """What `--config` gives: TrainConfig fields and the `[world]` table's WorldConfig fields
    (both partial: the preset's and the world's defaults fill the rest)."""

    train: dict[str, Any] = dataclasses.field(default_factory=dict)
    world: dict[str, Any] = dataclasses.field(default_factory=dict)


def read_config(source: str | Path | None) -> ConfigFile:
    """A JSON or TOML file of TrainConfig fields (or inline JSON text starting with `{`).
    Fields may sit at the top or in a `[train]` table; a `[world]` table holds WorldConfig
    fields, checked here (unknown fields and wrong types are one-line errors)."""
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
    resolve_world(world)  # fail now, with the field's name, not when the run starts
    return ConfigFile(train=train, world=world)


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
    """Rebuild a stored (resolved) config."""
    return from_dict(TrainConfig, _jsonable(data))


def _jsonable(data: dict[str, Any]) -> dict[str, Any]:
    """Tuples as lists, as they come from JSON, so `from_dict` checks them alike."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}
