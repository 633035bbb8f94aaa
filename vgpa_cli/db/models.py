"""The results database: typed SQLAlchemy 2 models (docs/design.md §7).

Tables (names and columns are a contract shared by training, evaluation and reports):

- `meta`: key/value; `schema_version` is the version of this file's layout.
- `runs`: one training run (method, preset, resolved config and world as JSON text, seed,
  code version with a dirty flag, status RUNNING/FINISHED/FAILED/KILLED,
  start/finish/heartbeat times, progress counters).
- `epochs`: one row per finished epoch of a run: greedy validation success (Fig. 2/3), the
  vision-guided episode count D of Eq. 3, the PAES schedule (Eqs. 4–6), cumulative counters.
- `episodes`: one row per training episode; `options`: one row per high-level step.
- `evaluations`: one evaluation of a method on a suite — what Table I keys a row by: the suite
  by content (`suite_hash`), perception, detector and its weights, domain shift, world;
  `trials`: its scene × trial results.

Only portable types are used (no SQLite-only SQL), so any SQLAlchemy URL works, PostgreSQL
included. Times are UTC.

Schema history (`db.engine` migrates a version-1 database in place, by `ALTER TABLE ADD
COLUMN`; `MIGRATIONS` lists what each version added):
- 1: issue 4's tables.
- 2 (issue 14): `runs.world_config`; `evaluations.suite_hash`, `suite_split`, `weights`,
  `shift`, `shift_params`, `world_config`; `trials.search_time_s`. Rows migrated from
  version 1 have NULL there (unknown), and `shift` ''.
- 3 (issue 15): `trials.shift_sample`, the trial's draw of its evaluation's domain shift
  (NULL: no shift, or a trial written before version 3).
- 4 (issue 26): `runs.settings_from`, where each of the run's settings that differs from the
  plain defaults came from (NULL: a run stored before version 4).
- 5 (issue 27): `evaluations.calibrate`, the camera's self-calibration (`none`, `cup`;
  'none' for every evaluation before it, which had none), and `trials.calibration`, what
  the trial's calibration found (NULL without one).
- 6 (issue 31): `evaluations.purpose`, what an evaluation was made to choose (a seed, an arm,
  a setting: `choose seed of vgpa-ibrl`, …); NULL for one that reports or was made before.
"""

from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import (
    Boolean, DateTime, Float, ForeignKey, Integer, String, Text, UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

SCHEMA_VERSION = 6
"""Bump when a table or column changes (and add the change to `MIGRATIONS`); a database of
a version that cannot be migrated is refused with one line."""

RUN_STATUSES = ("RUNNING", "FINISHED", "FAILED", "KILLED")


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class Base(DeclarativeBase):
    pass


class Meta(Base):
    __tablename__ = "meta"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(String(256))


class Run(Base):
    __tablename__ = "runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    method: Mapped[str] = mapped_column(String(64), index=True)
    preset: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16), default="RUNNING")
    config: Mapped[str] = mapped_column(Text)
    """The resolved config, JSON text."""
    seed: Mapped[int] = mapped_column(Integer)
    code_version: Mapped[str] = mapped_column(String(128))
    """Package version + git commit, `.dirty` when the tree had uncommitted changes."""
    world_config: Mapped[str | None] = mapped_column(Text, nullable=True)
    """The resolved `WorldConfig` the run trained in, JSON text (NULL: a schema-1 run, which
    trained in the default world)."""
    settings_from: Mapped[str | None] = mapped_column(Text, nullable=True)
    """JSON object: each setting of `config` and `world_config` (`world.task.push_goal`) that
    differs from the plain defaults → the layer it came from (`preset`, `method`, `file`,
    `flag`; `training.methods.resolve_settings`). NULL: not recorded (before schema 4)."""
    run_dir: Mapped[str] = mapped_column(String(1024))
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    epochs_done: Mapped[int] = mapped_column(Integer, default=0)
    episodes_done: Mapped[int] = mapped_column(Integer, default=0)
    env_steps: Mapped[int] = mapped_column(Integer, default=0)


class Epoch(Base):
    __tablename__ = "epochs"
    __table_args__ = (UniqueConstraint("run_id", "epoch", name="uq_epochs_run_epoch"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    epoch: Mapped[int] = mapped_column(Integer)
    """1-based."""
    high_success: Mapped[float] = mapped_column(Float)
    low_success: Mapped[float] = mapped_column(Float)
    vg_episodes: Mapped[int] = mapped_column(Integer, default=0)
    """D of Eq. 3: this epoch's vision-guided episodes."""
    episodes_total: Mapped[int] = mapped_column(Integer, default=0)
    env_steps_total: Mapped[int] = mapped_column(Integer, default=0)
    wall_time_s: Mapped[float] = mapped_column(Float, default=0.0)
    ema_high: Mapped[float | None] = mapped_column(Float, nullable=True)
    alpha_push: Mapped[float | None] = mapped_column(Float, nullable=True)
    alpha_grasp: Mapped[float | None] = mapped_column(Float, nullable=True)
    sigma_push: Mapped[float | None] = mapped_column(Float, nullable=True)
    sigma_grasp: Mapped[float | None] = mapped_column(Float, nullable=True)
    gamma_push: Mapped[float | None] = mapped_column(Float, nullable=True)
    gamma_grasp: Mapped[float | None] = mapped_column(Float, nullable=True)
    s_push: Mapped[float | None] = mapped_column(Float, nullable=True)
    s_grasp: Mapped[float | None] = mapped_column(Float, nullable=True)
    extra: Mapped[str | None] = mapped_column(Text, nullable=True)
    """Anything else a method logs per epoch, JSON text."""
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Episode(Base):
    __tablename__ = "episodes"
    __table_args__ = (UniqueConstraint("run_id", "episode", name="uq_episodes_run_episode"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    epoch: Mapped[int] = mapped_column(Integer)
    episode: Mapped[int] = mapped_column(Integer)
    """0-based index within the run."""
    scenario_id: Mapped[str] = mapped_column(String(128))
    level: Mapped[str] = mapped_column(String(16))
    vision_guided: Mapped[bool] = mapped_column(Boolean, default=False)
    success: Mapped[int] = mapped_column(Integer)
    """1 = harvested."""
    failure_reason: Mapped[str | None] = mapped_column(String(32), nullable=True)
    steps: Mapped[int] = mapped_column(Integer, default=0)
    n_options: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class OptionStep(Base):
    __tablename__ = "options"
    __table_args__ = (UniqueConstraint("run_id", "episode", "k", name="uq_options_run_ep_k"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    episode: Mapped[int] = mapped_column(Integer)
    k: Mapped[int] = mapped_column(Integer)
    """Index of the high-level step within the episode."""
    option: Mapped[int] = mapped_column(Integer)
    """0 push, 1 grasp."""
    source: Mapped[str] = mapped_column(String(16))
    """`policy` or `vision`."""
    steps: Mapped[int] = mapped_column(Integer, default=0)
    achieved: Mapped[int] = mapped_column(Integer, default=0)


class Evaluation(Base):
    __tablename__ = "evaluations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    method: Mapped[str] = mapped_column(String(64), index=True)
    run_id: Mapped[int | None] = mapped_column(
        ForeignKey("runs.id", ondelete="SET NULL"), nullable=True)
    """Null for the scripted baselines."""
    suite: Mapped[str] = mapped_column(String(1024))
    """The suite's folder as given (where it was, not what it was: see `suite_hash`)."""
    suite_hash: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    """SHA-256 of the suite's canonical scenario content (`vgpa_cli.suites.suite_hash`): a
    regenerated suite is a new suite. NULL: evaluated before schema 2, content unknown."""
    suite_split: Mapped[str | None] = mapped_column(String(32), nullable=True)
    """The split its scenarios belong to (`test` = held out, `train`, or several)."""
    perception: Mapped[str] = mapped_column(String(16))
    """`state` or `camera`."""
    detector: Mapped[str | None] = mapped_column(String(32), nullable=True)
    weights: Mapped[str | None] = mapped_column(String(64), nullable=True)
    """SHA-256 (first 16 hex digits) of the detector's weights file, NULL without one."""
    shift: Mapped[str] = mapped_column(String(64), default="", server_default="")
    """Name of the domain shift trials were sampled under; '' for none. Table I never pools
    shifted and unshifted trials."""
    shift_params: Mapped[str | None] = mapped_column(Text, nullable=True)
    """The shift's parameters, JSON text."""
    world_config: Mapped[str | None] = mapped_column(Text, nullable=True)
    """The `WorldConfig` the evaluation ran in, JSON text."""
    calibrate: Mapped[str] = mapped_column(String(32), default="none", server_default="none")
    """How the camera knew its pose (`PerceptionConfig.label()`: `none`, `cup`): a key of
    Table I's rows of its own. 'none' under state perception, where no camera is used."""
    trials_per_scene: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished: Mapped[bool] = mapped_column(Boolean, default=False)
    purpose: Mapped[str | None] = mapped_column(String(256), nullable=True)
    """What the evaluation was made to choose (docs/design.md §6, "A choice is a record"): e.g.
    `choose seed: vgpa-ibrl`, `choose arm: push bench`; NULL for a report."""


class Trial(Base):
    __tablename__ = "trials"
    __table_args__ = (UniqueConstraint("evaluation_id", "scenario_id", "trial",
                                       name="uq_trials_eval_scene_trial"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    evaluation_id: Mapped[int] = mapped_column(
        ForeignKey("evaluations.id", ondelete="CASCADE"), index=True)
    scenario_id: Mapped[str] = mapped_column(String(128))
    level: Mapped[str] = mapped_column(String(16))
    trial: Mapped[int] = mapped_column(Integer)
    success: Mapped[int] = mapped_column(Integer)
    failure_reason: Mapped[str | None] = mapped_column(String(32), nullable=True)
    harvest_time_s: Mapped[float] = mapped_column(Float)
    """sim_time_s + compute_time_s."""
    sim_time_s: Mapped[float] = mapped_column(Float)
    compute_time_s: Mapped[float] = mapped_column(Float)
    """Perception + decision wall time; a planner's search (`search_time_s`) is not in it."""
    steps: Mapped[int] = mapped_column(Integer)
    search_time_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    """A privileged planner's search time (the oracle's), apart from harvest time; NULL for
    every other method."""
    shift_sample: Mapped[str | None] = mapped_column(Text, nullable=True)
    """The trial's draw of the evaluation's domain shift (`ShiftSample` as JSON text: the
    factors and offsets this trial's world had); NULL without a shift. Reproducible from the
    trial seed and `evaluations.shift_params`, stored so a report can bin trials by it
    without the suite's files or this build's sampling code."""
    calibration: Mapped[str | None] = mapped_column(Text, nullable=True)
    """What the camera's self-calibration found at the trial's start (`Calibration.record()`
    as JSON text: ok, the reason it kept the nominal pose if not, residual, points, the
    correction; `refits`/`refits_failed` with `calibrate_every`); NULL without one."""


MIGRATIONS: dict[int, list[tuple[str, str, str]]] = {
    2: [("runs", "world_config", "TEXT"),
        ("evaluations", "suite_hash", "VARCHAR(64)"),
        ("evaluations", "suite_split", "VARCHAR(32)"),
        ("evaluations", "weights", "VARCHAR(64)"),
        ("evaluations", "shift", "VARCHAR(64) NOT NULL DEFAULT ''"),
        ("evaluations", "shift_params", "TEXT"),
        ("evaluations", "world_config", "TEXT"),
        ("trials", "search_time_s", "FLOAT")],
    3: [("trials", "shift_sample", "TEXT")],
    4: [("runs", "settings_from", "TEXT")],
    5: [("evaluations", "calibrate", "VARCHAR(32) NOT NULL DEFAULT 'none'"),
        ("trials", "calibration", "TEXT")],
    6: [("evaluations", "purpose", "VARCHAR(256)")],
}
"""What each schema version added: (table, column, portable SQL type) for `ALTER TABLE ADD
COLUMN`, from the previous version."""
