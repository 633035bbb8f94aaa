"""`vgpa runs`: the training runs in the results database.

Examples:
    vgpa runs list
    vgpa runs show 3 --db sqlite:///runs/vgpa.db
"""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table

from vgpa_cli.cli._common import DbOption, console

app = typer.Typer(help="List and inspect training runs.", no_args_is_help=True)


def _when(t) -> str:
    return t.strftime("%Y-%m-%d %H:%M:%S") if t is not None else "–"


@app.command("list")
def list_(db: DbOption = None) -> None:
    """A table of every run: id, name, method, status, progress, heartbeat.

    Example: vgpa runs list --db sqlite:///runs/vgpa.db
    """
    from vgpa_cli.db.store import Store

    runs = Store(db, create=False).list_runs()
    table = Table(title=f"{len(runs)} runs")
    for col in ("id", "name", "method", "preset", "seed", "status", "epochs", "episodes",
                "env steps", "started (UTC)", "heartbeat (UTC)"):
        table.add_column(col, justify="right" if col in ("id", "seed", "epochs", "episodes",
                                                         "env steps") else "left")
    for r in runs:
        table.add_row(str(r.id), r.name, r.method, r.preset, str(r.seed), r.status,
                      str(r.epochs_done), str(r.episodes_done), str(r.env_steps),
                      _when(r.started_at), _when(r.heartbeat_at))
    console.print(table)


@app.command("show")
def show(
    run_id: Annotated[int, typer.Argument(help="The run id (see `vgpa runs list`).")],
    db: DbOption = None,
) -> None:
    """One run: its record, config, last epochs and evaluations.

    Example: vgpa runs show 3
    """
    from vgpa_cli.db.store import Store

    store = Store(db, create=False)
    r = store.get_run(run_id)
    info = Table(show_header=False, title=f"run {r.id}: {r.name}")
    info.add_column("field")
    info.add_column("value")
    for k, v in (("method", r.method), ("preset", r.preset), ("status", r.status),
                 ("seed", r.seed), ("code version", r.code_version), ("run dir", r.run_dir),
                 ("started (UTC)", _when(r.started_at)), ("finished (UTC)", _when(r.finished_at)),
                 ("heartbeat (UTC)", _when(r.heartbeat_at)), ("epochs", r.epochs_done),
                 ("episodes", r.episodes_done), ("env steps", r.env_steps)):
        info.add_row(k, str(v))
    console.print(info)
    console.print("config: " + json.dumps(r.config, sort_keys=True), markup=False,
                  highlight=False)
    console.print("world: " + world_summary(r.world_config), markup=False, highlight=False)
    epochs = store.epochs_frame([r.id]).tail(10)
    if not epochs.empty:
        t = Table(title="last epochs")
        for col in ("epoch", "high success", "low success", "VG episodes", "episodes",
                    "env steps", "wall (s)"):
            t.add_column(col, justify="right")
        for e in epochs.itertuples():
            t.add_row(str(e.epoch), f"{e.high_success:.3f}", f"{e.low_success:.3f}",
                      str(e.vg_episodes), str(e.episodes_total), str(e.env_steps_total),
                      f"{e.wall_time_s:.0f}")
        console.print(t)
    evals = store.list_evaluations(run_id=r.id)
    if evals:
        from vgpa_cli.suites import short

        t = Table(title="evaluations")
        for col in ("id", "suite", "content", "split", "perception", "detector", "shift",
                    "trials", "finished", "created (UTC)"):
            t.add_column(col)
        for e in evals:
            t.add_row(str(e.id), e.suite, short(e.suite_hash) or "–", e.suite_split or "–",
                      e.perception, e.detector or "–", e.shift or "–", str(e.n_trials),
                      str(e.finished), _when(e.created_at))
        console.print(t)


def world_summary(world: dict | None) -> str:
    """The fields of a run's world that differ from the default world ('default' if none;
    a run stored before schema 2 trained in the default world)."""
    from vgpa_cli.config import WorldConfig

    def flat(d: dict, prefix: str = "") -> dict:
        out: dict = {}
        for k, v in d.items():
            out |= flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
        return out

    if world is None:
        return "default (not recorded: a run from before schema 2)"
    base, mine = flat(json.loads(json.dumps(WorldConfig().to_dict()))), flat(world)
    changed = {k: v for k, v in mine.items() if base.get(k) != v}
    return ", ".join(f"{k} = {v!r}" for k, v in sorted(changed.items())) or "default"
