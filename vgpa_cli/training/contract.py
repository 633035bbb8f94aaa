"""The contract every training loop keeps with the rest of vgpa.

A loop (`train_vgpa`, `train_hac`, `train_flat`, …) is a function with the signature of
`TrainFunction`. It reports through a `Sink` (the results database's rows, bound to one run)
and an optional `Progress` (the display), so it knows neither SQL nor rich; `Hooks` let tests
and tools act after every episode (a hook may raise KeyboardInterrupt, as Ctrl-C does).

What a loop hands over:
- per episode an `EpisodeResult`, through `record_episode`, which also counts it in the
  `LoopState` a resume must continue;
- per epoch one `epochs` row, built by `epoch_row` (the same columns for every method; a
  method without vision guidance or PAES leaves those columns empty), through `record_epoch`,
  after the epoch's checkpoint is written.

This module imports no algorithm, so every loop and the method registry can import it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from vgpa_cli.scenarios.model import Scenario

if TYPE_CHECKING:
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.training.config import TrainConfig


def ema(previous: float, value: float, beta: float) -> float:
    """Exponential moving average: β·previous + (1 − β)·value (β = 0 keeps only the latest):
    EMA(sr_h) of Eq. 3 and PAES's smoothed per-stage success S."""
    return beta * previous + (1.0 - beta) * value


@dataclass
class LoopState:
    """Every counter of a training loop that a resume must continue (saved in a checkpoint's
    `state.json`)."""

    epoch: int = 0
    """Epochs finished."""
    episode: int = 0
    """Episodes finished (the next episode's 0-based index in the run)."""
    env_steps: int = 0
    ema_high: float = 0.0
    """EMA(sr_h) of Eq. 3."""
    wall_time_s: float = 0.0
    """Training wall time so far (s), over all sessions of the run."""
    first_reached: dict[str, int | None] = field(default_factory=lambda: {"0.9": None,
                                                                          "0.97": None})
    """Episodes done when validation first reached 90 % / 97 % high-level success."""

    def close_epoch(self, epoch: int, high_success: float, ema_beta: float,
                    seconds: float) -> None:
        """The bookkeeping every training loop does after an epoch's validation: EMA(sr_h)
        for Eq. 3, the epoch and wall-time counters, and the first time 90 % / 97 % was met."""
        self.ema_high = ema(self.ema_high, high_success, ema_beta)
        self.epoch = epoch
        self.wall_time_s += seconds
        for level in ("0.9", "0.97"):
            if self.first_reached[level] is None and high_success >= float(level):
                self.first_reached[level] = self.episode


@dataclass
class EpisodeResult:
    """One training episode (trial) as the `episodes` and `options` rows record it."""

    scenario: Scenario
    vision_guided: bool
    goal: np.ndarray
    success: int
    failure_reason: str | None
    steps: int
    options: list[dict] = field(default_factory=list)
    """Per option: option, source, steps, achieved (empty for methods without options)."""
    start: str = "scenario"
    """Where the trial began: the scenario's own start, or a training curriculum's
    (`after-push`, `pre-grasp`)."""


class Sink(Protocol):
    """Where a run's rows go (the results database's store, bound to one run)."""

    def episode(self, state: LoopState, epoch: int, result: EpisodeResult) -> None: ...
    def epoch(self, state: LoopState, row: dict[str, Any]) -> None: ...


class Progress(Protocol):
    def start(self, cfg: TrainConfig, state: LoopState) -> None: ...
    def episode(self, epoch: int, k: int, m2: int, result: EpisodeResult) -> None: ...
    def epoch(self, row: dict[str, Any]) -> None: ...


@dataclass
class Hooks:
    """Test and tooling hooks: called after every episode (may raise KeyboardInterrupt)."""

    after_episode: Callable[[LoopState], None] | None = None


class LowLevelStart(Protocol):
    """How a method's low level starts, when it does not start from scratch: its method
    record's `start` (`training.methods.Method.start`). The loop that builds the low level
    calls it; it knows the loop's agent, the loop does not know it (so VGPA's loop imports
    no demonstration method)."""

    def model_class(self, cfg: TrainConfig) -> tuple[type, dict[str, Any]]:
        """The SB3 class of the low-level models and its extra constructor arguments."""

    def begin(self, agent: Any, run_dir: Path, log: Callable[..., None] | None) -> None:
        """Before the first epoch of a new run: e.g. DAgger from a teacher, then a
        fine-tuning by reward."""

    def attach(self, agent: Any, run_dir: Path) -> None:
        """After the agent is built, begun or resumed: what a checkpoint does not hold
        (a demonstration buffer, recorded once into `run_dir`)."""


class TrainFunction(Protocol):
    """A method's training loop: train `cfg.run.epochs` epochs in `world`, resuming from the
    checkpoint in `run_dir` when asked; returns the final loop state. `start` is the
    method's `LowLevelStart` (None: the loop's own)."""

    def __call__(self, cfg: TrainConfig, run_dir: Path, sink: Sink,
                 progress: Progress | None = None, resume: bool = False,
                 hooks: Hooks | None = None, world: WorldConfig | None = None,
                 start: LowLevelStart | None = None) -> LoopState: ...


def validation_seed(scenario: Scenario) -> int:
    """A fixed reset seed per validation scene: every epoch of every method meets the same
    worlds and noise."""
    return int(np.random.SeedSequence([int(scenario.seed), 7]).generate_state(1)[0])


def record_episode(state: LoopState, epoch: int, k: int, m2: int, result: EpisodeResult,
                   sink: Sink, progress: Progress | None, hooks: Hooks) -> None:
    """What every training loop does after an episode: count it, write its row, show it,
    and give the hooks their turn (they may raise KeyboardInterrupt)."""
    state.env_steps += result.steps
    sink.episode(state, epoch, result)
    state.episode += 1
    if progress:
        progress.episode(epoch, k, m2, result)
    if hooks.after_episode:
        hooks.after_episode(state)


SCHEDULE_COLUMNS = tuple(f"{k}_{j}" for k in ("alpha", "sigma", "gamma", "s")
                         for j in ("push", "grasp"))
"""The PAES columns of an epoch row (Eqs. 4–6 per stage), empty for methods without PAES."""


def epoch_row(epoch: int, validation: dict[str, float], state: LoopState,
              extra: dict[str, Any], vg_episodes: int = 0,
              schedule: dict[str, float] | None = None) -> dict[str, Any]:
    """The `epochs` row of any method: validation success, the vision-guided count D of
    Eq. 3, the counters, the PAES schedule (`SCHEDULE_COLUMNS`, None without PAES), and the
    method's own `extra` (plus the first episodes reaching 90 % / 97 %)."""
    row: dict[str, Any] = dict(
        epoch=epoch, high_success=validation["high_success"],
        low_success=validation["low_success"], vg_episodes=vg_episodes,
        episodes_total=state.episode, env_steps_total=state.env_steps,
        wall_time_s=state.wall_time_s, ema_high=state.ema_high,
        **{c: None for c in SCHEDULE_COLUMNS},
        extra={**extra, "first_reached": dict(state.first_reached)})
    row.update(schedule or {})
    return row


def record_epoch(state: LoopState, row: dict[str, Any], sink: Sink,
                 progress: Progress | None) -> None:
    """After the epoch's checkpoint: write its row and show it."""
    sink.epoch(state, row)
    if progress:
        progress.epoch(row)
