"""`vgpa sweep`: methods × seeds on one preset, one process per run, resumable.

Examples:
    vgpa sweep --methods vgpa,no-vg,no-paes,hac,flat --seeds 0-2 --preset default --workers 2
    vgpa sweep --methods vgpa,hac --seeds 0-2 --preset smoke --backend ray
    vgpa sweep --methods vgpa,hac --seeds 0-4 --backend ray --address ray://head:10001 \\
        --db postgresql://vgpa@dbhost/vgpa
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from vgpa_cli.cli._common import DbOption, check_config, console
from vgpa_cli.paths import check_in_dir, check_out_dir
from vgpa_cli.errors import VgpaError
from vgpa_cli.training.methods import TRAINED_NAMES


def sweep_command(
    methods: Annotated[str, typer.Option("--methods", help="Comma-separated trained methods: "
                                         + ", ".join(TRAINED_NAMES) + ".")]
    = "vgpa,no-vg,no-paes,hac,flat",
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds: a range 0-2, a list 0,3,5.")]
    = "0-2",
    preset: Annotated[str, typer.Option("--preset", help="smoke, default or paper.")]
    = "default",
    workers: Annotated[int, typer.Option("--workers", help="Runs at once (processes or Ray "
                                         "tasks); each run uses one CPU.")] = 1,
    backend: Annotated[str, typer.Option("--backend", help="local (process pool) or ray.")]
    = "local",
    address: Annotated[str | None, typer.Option("--address", help="Ray cluster address "
                                                "(ray backend; default: a local instance).")]
    = None,
    scenarios: Annotated[Path | None, typer.Option("--scenarios", help="Training scenario "
                                                   "folder (default scenarios/train).")] = None,
    config: Annotated[str | None, typer.Option(
        "--config", help="JSON or TOML file (or inline JSON) of TrainConfig fields for every "
        "run; its [world] table sets the runs' world.")] = None,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where run folders go.")]
    = Path("runs"),
    db: DbOption = None,
) -> None:
    """Train every method × seed; finished runs are skipped and unfinished ones resumed, so
    running the same sweep again after a crash does only what is missing.

    Then `vgpa report` draws Fig. 2, Fig. 3 and the tables over the seeds.

    Example: vgpa sweep --methods vgpa,no-vg,no-paes,hac,flat --seeds 0-2 --preset default --workers 2
    """
    from vgpa_cli.db.engine import resolve_url
    from vgpa_cli.db.store import Store
    from vgpa_cli.training.config import read_config
    from vgpa_cli.training.sweep import (
        JobResult, find_existing, job_config, job_world, parse_methods, parse_seeds, plan_sweep,
        run_sweep,
    )

    check_config(config)
    check_out_dir(runs_dir, "--runs-dir")
    if scenarios is not None:
        check_in_dir(scenarios, "--scenarios")
    file = read_config(config)
    overrides: dict[str, Any] = dict(file.train)
    if scenarios is not None:
        if not scenarios.is_dir():
            raise VgpaError(f"scenario folder not found: {scenarios}")
        overrides["run"] = {**overrides.get("run", {}), "scenarios": str(scenarios)}
    for key in ("seed", "method", "preset"):
        if key in overrides:
            raise VgpaError(f"config file: '{key}' is set by the sweep itself")
    url = resolve_url(db)
    store = Store(url)  # check the database (schema version) before starting anything
    jobs = plan_sweep(parse_methods(methods), parse_seeds(seeds), preset, url, runs_dir,
                      overrides, world=file.world, claims=file.claims)
    configs = [(job_config(j), job_world(j)) for j in jobs]
    total_epochs = sum(c.run.epochs for c, _ in configs)
    console.print(f"sweep: {len(jobs)} runs ({methods} × seeds {seeds}, preset {preset}) on "
                  f"{backend} with {workers} worker(s) → {url}")

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), TextColumn("{task.fields[note]}"), console=console)
    runs_task = bar.add_task("runs", total=len(jobs), note="")
    epochs_task = bar.add_task("epochs", total=total_epochs, note="")
    last_poll = [0.0]

    def poll() -> None:  # epochs done over the sweep's runs, read from the database
        import time
        if time.monotonic() - last_poll[0] < 2.0:
            return
        last_poll[0] = time.monotonic()
        done = 0
        for c, w in configs:
            rec = find_existing(store, c, w)
            done += rec.epochs_done if rec is not None else 0
        bar.update(epochs_task, completed=done)

    def finished(r: JobResult) -> None:
        bar.advance(runs_task)
        bar.update(runs_task, note=f"last: {r.method} s{r.seed} {r.action} ({r.status})")
        last_poll[0] = 0.0
        poll()

    with bar:
        results = run_sweep(jobs, workers=workers, backend=backend, address=address,
                            on_done=finished, on_tick=poll)
    table = Table(title="sweep")
    for col in ("method", "seed", "run", "action", "status", "epochs", "final high", "wall s"):
        table.add_column(col)
    for r in sorted(results, key=lambda r: (r.method, r.seed)):
        table.add_row(r.method, str(r.seed), str(r.run_id), r.action, r.status,
                      str(r.epochs_done),
                      "–" if r.final_high_success is None else f"{r.final_high_success:.0%}",
                      f"{r.wall_s:.0f}")
    console.print(table)
    failed = [r for r in results if r.status != "FINISHED"]
    if failed:
        raise VgpaError(f"{len(failed)} run(s) did not finish; run the same sweep again to "
                        "resume them")
