"""A training run's life in the results database: create or resume, train, mark the end.

`start_run` names the run (`<method>-<preset>-s<seed>-<UTC time>`), stores its resolved
`TrainConfig` and `WorldConfig` and its seed, and trains in that world; `resume_run` rebuilds
both from the run row, drops rows beyond the last checkpoint and continues every counter.
Ctrl-C (or SIGTERM) marks the run KILLED, any other error FAILED, the end FINISHED.
"""

from __future__ import annotations

import json
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from vgpa_cli.config import WorldConfig
from vgpa_cli.db.records import RunRecord
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.training import methods
from vgpa_cli.training.build import pick_scenarios
from vgpa_cli.training.checkpoint import saved_epoch
from vgpa_cli.training.config import TrainConfig, config_from_dict, resolve_world
from vgpa_cli.training.contract import EpisodeResult, Hooks, LoopState, Progress
from vgpa_cli.training.migrate import claims_of


@dataclass
class StoreSink:
    """Writes a run's episodes, options and epochs, one short transaction each, so a killed
    process loses at most the episode in flight."""

    store: Store
    run_id: int

    def episode(self, state: LoopState, epoch: int, result: EpisodeResult) -> None:
        i = state.episode
        self.store.add_episode(self.run_id, {
            "epoch": epoch, "episode": i, "scenario_id": result.scenario.id,
            "level": result.scenario.level, "vision_guided": result.vision_guided,
            "success": result.success, "failure_reason": result.failure_reason,
            "steps": result.steps, "n_options": len(result.options)}, [
            {"episode": i, "k": k, "option": o["option"], "source": o["source"],
             "steps": o["steps"], "achieved": int(o["achieved"])}
            for k, o in enumerate(result.options)], state.epoch, state.env_steps)

    def epoch(self, state: LoopState, row: dict[str, Any]) -> None:
        self.store.add_epoch(self.run_id, **row)
        self.store.heartbeat(self.run_id, state.epoch, state.episode, state.env_steps)


def run_name(cfg: TrainConfig) -> str:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    return f"{cfg.method}-{cfg.preset}-s{cfg.seed}-{stamp}"


def start_run(cfg: TrainConfig, store: Store, runs_dir: Path = Path("runs"),
              progress: Progress | None = None, hooks: Hooks | None = None,
              world: WorldConfig | None = None, sources: dict[str, str] | None = None
              ) -> int:
    """Create the run row and train it; returns the run id."""
    run_id = create_run(cfg, store, runs_dir, world, sources)
    train_run(run_id, store, progress, hooks)
    return run_id


def create_run(cfg: TrainConfig, store: Store, runs_dir: Path = Path("runs"),
               world: WorldConfig | None = None, sources: dict[str, str] | None = None
               ) -> int:
    """The run's row (RUNNING, resolved config and world, seed, and `sources`: where each
    non-default setting came from, `methods.RunSettings`) and its folder; returns the run
    id. Refuses, before writing anything, a method that contradicts its config and a
    training suite holding held-out test scenarios."""
    _check_trainable(cfg)
    pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios)
    world = world or WorldConfig()
    name = run_name(cfg)
    run_dir = Path(runs_dir) / name
    if run_dir.exists():  # two runs in the same second: make the name unique
        name = f"{name}-{len(list(Path(runs_dir).glob(name + '*')))}"
        run_dir = Path(runs_dir) / name
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    (run_dir / "world.json").write_text(json.dumps(world.to_dict(), indent=2) + "\n")
    return store.create_run(name, cfg.method, cfg.preset, cfg.to_dict(), cfg.seed,
                            str(run_dir), world_config=world.to_dict(), settings_from=sources)


def train_run(run_id: int, store: Store, progress: Progress | None = None,
              hooks: Hooks | None = None) -> None:
    """Train a freshly created run from its first epoch."""
    rec = store.get_run(run_id)
    _execute(rec, store, progress, hooks, resume=False)


def resume_run(run_id: int, store: Store, progress: Progress | None = None,
               hooks: Hooks | None = None) -> int:
    """Continue run `run_id` from its last epoch-end checkpoint."""
    rec = store.get_run(run_id)
    if rec.status == "FINISHED":
        raise VgpaError(f"run {run_id} has finished ({rec.epochs_done} epochs): nothing to resume")
    _check_trainable(config_from_dict(rec.config), f"run {run_id}: ", claims_of(rec.config))
    store.delete_after(run_id, saved_epoch(Path(rec.run_dir)))
    store.set_status(run_id, "RUNNING")
    _execute(store.get_run(run_id), store, progress, hooks, resume=True)
    return run_id


def run_world(rec: RunRecord) -> WorldConfig:
    """The world a run trained in (a run stored before schema 2 has none: the defaults it
    was trained with)."""
    return resolve_world(rec.world_config)


def _check_trainable(cfg: TrainConfig, where: str = "",
                     claims: dict[str, Any] | None = None) -> None:
    """The config's method is a trained method and the config (with what an old stored
    config claimed of it: `training.migrate`) is what its name stands for."""
    try:
        methods.check_consistent(cfg, claims)
    except VgpaError as e:
        raise VgpaError(f"{where}{e}") from None


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Inside: SIGTERM (a scheduler's or `kill`'s stop) raises KeyboardInterrupt like Ctrl-C,
    so the run is marked KILLED, not left RUNNING. Also the way to stop a run started in the
    background by a script: a shell without job control starts background jobs with SIGINT
    ignored, and Python keeps it ignored, so Ctrl-C/`kill -INT` never reach them. Outside
    the main thread (no signals there) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _execute(rec: RunRecord, store: Store, progress: Progress | None, hooks: Hooks | None,
             resume: bool) -> None:
    cfg = config_from_dict(rec.config)
    m = methods.method(cfg.method, methods.TRAINED)
    train = m.train_function()
    run_id = rec.id
    try:
        with terminate_as_interrupt():
            train(cfg, Path(rec.run_dir), StoreSink(store, run_id), progress, resume=resume,
                  hooks=hooks, world=run_world(rec), start=m.low_level_start())
    except KeyboardInterrupt:
        store.set_status(run_id, "KILLED")
        raise
    except BaseException:
        store.set_status(run_id, "FAILED")
        raise
    store.set_status(run_id, "FINISHED")
