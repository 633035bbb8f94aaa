"""`vgpa runs`: the training runs in the results database.

Examples:
    vgpa runs list
    vgpa runs list --wide
    vgpa runs list --json | jq -r 'select(.status == "FINISHED") | .id'
    vgpa runs show 3 --db sqlite:///runs/vgpa.db
"""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer
from rich import box
from rich.cells import cell_len
from rich.console import Console
from rich.table import Table

from vgpa_cli.cli._common import DbOption, console, print_settings
from vgpa_cli.reports.runs import percent, run_rows, world_summary

app = typer.Typer(help="List and inspect training runs.", no_args_is_help=True,
                  rich_markup_mode="markdown")


def _when(t) -> str:
    return t.strftime("%Y-%m-%d %H:%M:%S") if t is not None else "–"


def _iso(text: str | None) -> str:
    return text.replace("T", " ")[:19] if text else "–"


COLUMNS: dict[str, tuple[str, Any]] = {
    # key: (header, the cell of a `run_rows` row), in the order they are shown
    "id": ("id", lambda r: str(r["id"])),
    "name": ("name", lambda r: r["name"]),
    "method": ("method", lambda r: r["method"]),
    "preset": ("preset", lambda r: r["preset"]),
    "seed": ("seed", lambda r: str(r["seed"])),
    "status": ("status", lambda r: r["status"]),
    "epochs": ("epochs", lambda r: str(r["epochs_done"])),
    "val": ("val %", lambda r: percent(r["last_high_success"])),
    "episodes": ("episodes", lambda r: str(r["episodes_done"])),
    "env_steps": ("env steps", lambda r: str(r["env_steps"])),
    "started": ("started (UTC)", lambda r: _iso(r["started_at"])),
    "heartbeat": ("heartbeat (UTC)", lambda r: _iso(r["heartbeat_at"])),
}
CORE = ("id", "name", "method", "seed", "status", "epochs", "val")
"""Always shown, uncut at 80 columns (the names `vgpa train` gives included)."""
EXTRA = ("preset", "heartbeat", "started", "episodes", "env_steps")
"""Added, in this order, while the terminal is wide enough; `--wide` shows all."""
NUMERIC = {"id", "seed", "epochs", "val", "episodes", "env_steps"}


def runs_table(rows: list[dict], keys: list[str], gap: int = 2,
               name_width: int | None = None) -> Table:
    """The runs as a borderless table of the columns `keys` (in `COLUMNS` order), `gap`
    (1 or 2) characters apart, no cell wrapped; names cut to `name_width` if given."""
    table = Table(title=f"{len(rows)} runs", box=box.SIMPLE_HEAD, show_edge=False,
                  pad_edge=False, padding=(0, gap - 1, 0, 0))
    chosen = [k for k in COLUMNS if k in keys]
    for k in chosen:
        table.add_column(COLUMNS[k][0], justify="right" if k in NUMERIC else "left",
                         no_wrap=True, max_width=name_width if k == "name" else None)
    for r in rows:
        table.add_row(*(COLUMNS[k][1](r) for k in chosen))
    return table


def _widths(rows: list[dict]) -> dict[str, int]:
    """Each column's width uncut: its header's or its longest cell's."""
    return {k: max([cell_len(head)] + [cell_len(cell(r)) for r in rows])
            for k, (head, cell) in COLUMNS.items()}


def _span(widths: dict[str, int], keys: list[str], gap: int) -> int:
    return sum(widths[k] for k in keys) + gap * (len(keys) - 1)


def fitting_table(rows: list[dict], width: int) -> Table:
    """The core columns (two characters apart, one if two do not fit), then every extra
    column that still fits in `width`. Below the core's own width only the names are cut."""
    w = _widths(rows)
    keys = list(CORE)
    gap = 2 if _span(w, keys, 2) <= width else 1
    for extra in EXTRA:
        if _span(w, keys + [extra], gap) <= width:
            keys.append(extra)
    over = _span(w, keys, gap) - width
    return runs_table(rows, keys, gap, max(8, w["name"] - over) if over > 0 else None)


@app.command("list")
def list_(
    wide: Annotated[bool, typer.Option("--wide", help="Every column, however wide the "
                                       "terminal.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per run and line "
                                          "(every field, config and world included), for "
                                          "scripts.")] = False,
    db: DbOption = None,
) -> None:
    """The runs: id, name, method, seed, status, epochs and `val %` (the last epoch's
    validation harvest success), then as many of preset, heartbeat, start time, episodes and
    env steps as the terminal fits; `vgpa runs show ID` has the rest.

    Example: vgpa runs list --db sqlite:///runs/vgpa.db
    """
    from vgpa_cli.db.store import Store

    rows = run_rows(Store(db, create=False))
    if as_json:
        for r in rows:
            typer.echo(json.dumps(r, sort_keys=True, default=str))
        return
    if wide:  # as wide as the columns need: a narrower terminal folds the lines itself
        needed = _span(_widths(rows), list(COLUMNS), 2)
        Console(width=max(console.width, needed)).print(runs_table(rows, list(COLUMNS)))
    else:
        console.print(fitting_table(rows, console.width))


@app.command("show")
def show(
    run_id: Annotated[int, typer.Argument(help="The run id (see `vgpa runs list`).")],
    db: DbOption = None,
) -> None:
    """One run: its record, config, its settings that differ from the plain defaults with
    the layer each came from (preset, method, file, flag), its last epochs and evaluations.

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
    from vgpa_cli.training.config import config_from_dict
    from vgpa_cli.training.methods import differences
    from vgpa_cli.training.migrate import is_flat

    # in today's parts, whatever layout it was stored in
    console.print("config: " + json.dumps(config_from_dict(r.config).to_dict(), sort_keys=True)
                  + (" (stored before the settings had parts; shown in today's names)"
                     if is_flat(r.config) else ""), markup=False, highlight=False)

    console.print("world: " + world_summary(r.world_config), markup=False, highlight=False)
    print_settings(differences(r.config, r.world_config, r.settings_from),
                   "settings that differ from the plain defaults"
                   + ("" if r.settings_from is not None else
                      " (where each came from was not recorded: a run stored before "
                      "schema 4)"))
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
