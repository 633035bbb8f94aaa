"""`vgpa train`: train VGPA (Algorithm 1) or a registered method into the results database.

Examples:
    vgpa train --method vgpa --preset smoke --seed 0 --scenarios scenarios/train
    vgpa train --preset default --seed 1 --db sqlite:///runs/vgpa.db
    vgpa train --preset default --config my.toml        # preset fields; its [world] table
    vgpa train --method no-paes --config '{"epochs": 50}'   # inline JSON
    vgpa train --resume 3                               # continue run 3 from its checkpoint
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import (
    BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
)

from vgpa_cli.cli._common import (
    DbOption, check_config, console, err_console, print_settings,
)
from vgpa_cli.paths import check_in_dir, check_out_dir
from vgpa_cli.errors import VgpaError
from vgpa_cli.training.methods import TRAINED_NAMES

EXAMPLE = "Example: vgpa train --method vgpa --preset smoke --seed 0 --scenarios scenarios/train"


class RichProgress:
    """The per-epoch display: an epoch bar, an episode bar, one line of metrics per epoch."""

    def __init__(self) -> None:
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                            MofNCompleteColumn(), TimeElapsedColumn(),
                            TextColumn("{task.fields[note]}"), console=console)
        self.t0 = time.perf_counter()

    def start(self, cfg, state) -> None:
        self.bar.start()
        self.epochs = self.bar.add_task("epochs", total=cfg.run.epochs, completed=state.epoch,
                                        note="")
        self.episodes = self.bar.add_task("episodes", total=cfg.run.episodes_per_epoch, note="")
        self.wins = 0

    def episode(self, epoch: int, k: int, m2: int, result) -> None:
        self.wins = (0 if k == 0 else self.wins) + result.success
        self.bar.update(self.episodes, completed=k + 1,
                        note=f"epoch {epoch}: train harvests {self.wins}/{k + 1}")

    def epoch(self, row: dict[str, Any]) -> None:
        self.bar.update(self.epochs, completed=row["epoch"],
                        note=f"val high {row['high_success']:.0%} low {row['low_success']:.0%}")
        s = "" if row["s_push"] is None else (
            f"  S=({row['s_push']:.2f}, {row['s_grasp']:.2f})"
            f"  α=({row['alpha_push']:.2f}, {row['alpha_grasp']:.2f})"
            f"  γ=({row['gamma_push']:.2f}, {row['gamma_grasp']:.2f})")
        self.bar.console.print(
            f"epoch {row['epoch']:>3}  high {row['high_success']:6.1%}  low "
            f"{row['low_success']:6.1%}  D={row['vg_episodes']:<3} episodes "
            f"{row['episodes_total']:<6} steps {row['env_steps_total']:<8}{s}")

    def note(self, **row: Any) -> None:
        """A line of a phase before the epochs (`vgpa-dagger`'s DAgger iterations)."""
        self.bar.console.print("  ".join(
            f"{k} {v:.4f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))

    def stop(self) -> None:
        if self.bar.live.is_started:  # stopping a display never started prints a blank line
            self.bar.stop()


def train(
    method: Annotated[str, typer.Option("--method", help="The method to train: "
                                        + ", ".join(TRAINED_NAMES) + ".")] = "vgpa",
    preset: Annotated[str, typer.Option("--preset", help="smoke (seconds), default (the "
                                        "2-core benchmark), paper (Sec. IV-A).")] = "default",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of everything.")] = 0,
    scenarios: Annotated[Path | None, typer.Option("--scenarios", help="Training scenario "
                                                   "folder (default scenarios/train).")] = None,
    db: DbOption = None,
    config: Annotated[str | None, typer.Option(
        "--config", help="JSON or TOML file (or inline JSON) of TrainConfig fields overriding "
        "the preset; a [world] table overrides WorldConfig fields of the run's world. A field "
        "that contradicts --method (e.g. paes = false for vgpa) is an error.")] = None,
    resume: Annotated[int | None, typer.Option("--resume", help="Continue this run id from "
                                               "its last checkpoint (other options ignored).")]
    = None,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where run folders go.")]
    = Path("runs"),
) -> None:
    """Train a method (VGPA by default) into the results database.

    The settings resolve in layers: the plain defaults, the preset, the method's own
    settings (what its reported Table I row was trained with, `vgpa_cli/data/methods/`), the
    --config file, the flags. So `--method M` alone trains row M. Before training, every
    setting that differs from the plain defaults is printed with the layer it came from;
    `vgpa runs show` prints the same for the stored run.

    The run stores its resolved config and world and trains in that world. Every epoch
    writes its metrics and a checkpoint (`runs/<run>/checkpoint`); every episode its row.
    Ctrl-C marks the run KILLED; --resume RUN_ID continues it. A training folder holding
    scenarios of the held-out test split is refused.

    Example: vgpa train --method vgpa --preset smoke --seed 0 --scenarios scenarios/train
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.training.methods import differences, resolve_settings
    from vgpa_cli.training.runner import create_run, resume_run, train_run

    check_config(config)
    check_out_dir(runs_dir, "--runs-dir")
    if scenarios is not None:
        check_in_dir(scenarios, "--scenarios")
    store = Store(db)
    progress = RichProgress()
    run_id: int | None = resume
    try:
        if resume is not None:
            rec = store.get_run(resume)
            console.print(f"resuming run {rec.id} ({rec.name}) after epoch {rec.epochs_done}")
            resume_run(resume, store, progress)
        else:
            overrides: dict[str, Any] = {"seed": seed}
            if scenarios is not None:
                if not scenarios.is_dir():
                    raise VgpaError(f"scenario folder not found: {scenarios}")
                overrides["run.scenarios"] = str(scenarios)
            settings = resolve_settings(method, preset, config, **overrides)
            cfg, world = settings.train, settings.world
            if not Path(cfg.run.scenarios).is_dir():
                raise VgpaError(f"scenario folder not found: {cfg.run.scenarios} "
                                "(run `vgpa scenarios gen` first)")
            run_id = create_run(cfg, store, runs_dir, world, settings.sources)
            print_settings(differences(cfg.to_dict(), world.to_dict(), settings.sources),
                           f"{method} on preset {preset}: settings that differ from the "
                           "plain defaults")
            console.print(f"run {run_id}: {store.get_run(run_id).name}")
            train_run(run_id, store, progress)
    except KeyboardInterrupt:
        progress.stop()
        err_console.print(f"interrupted: run {run_id} is marked KILLED; continue it with "
                          f"`vgpa train --resume {run_id}`")
        raise typer.Exit(130) from None
    finally:
        progress.stop()
    rec = store.get_run(run_id)
    console.print(f"run {rec.id} {rec.name}: {rec.status}, {rec.epochs_done} epochs, "
                  f"{rec.episodes_done} episodes, {rec.env_steps} env steps → {rec.run_dir}")
