"""What every command shares: the error boundary, option aliases, the console."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from typer.core import TyperGroup

from vgpa_cli.errors import VgpaError
from vgpa_cli.paths import PATH_FAULTS, check_in_file, os_error_line
from vgpa_cli.training.methods import BASELINE_NAMES

console = Console()
err_console = Console(stderr=True)

USER_ERROR = 2


class VgpaGroup(TyperGroup):
    """The root group: a known user error becomes one line and exit code 2, no traceback
    (the traceback only with VGPA_DEBUG=1). So does a path fault no command checked first
    (`paths.PATH_FAULTS`: a file where a folder is needed, a folder where a file is needed,
    no permission): it is the user's file system, not a bug."""

    def invoke(self, ctx: typer.Context):
        try:
            return super().invoke(ctx)
        except (VgpaError, *PATH_FAULTS) as e:
            if os.environ.get("VGPA_DEBUG") == "1":
                raise
            line = os_error_line(e) if isinstance(e, OSError) else str(e)
            typer.echo(f"error: {line}", err=True)
            raise typer.Exit(USER_ERROR) from None


def fail(message: str) -> None:
    """Stop with a user error from inside a command."""
    raise VgpaError(message)


DbOption = Annotated[
    str | None,
    typer.Option("--db", envvar="VGPA_DB", help="SQLAlchemy URL of the results database "
                 "(default sqlite:///runs/vgpa.db; also VGPA_DB)."),
]
SuiteArg = Annotated[Path, typer.Argument(help="A folder of scenario .json files.")]
BaselineOption = Annotated[str | None, typer.Option(
    "--baseline", help=f"A baseline: {', '.join(BASELINE_NAMES)} (oracle: privileged — the "
    "true world and a plan search in a copy of it, the ceiling of a suite).")]
PretrainedOption = Annotated[bool, typer.Option(
    "--pretrained", help="The policy shipped with the package instead of a baseline or a run "
    "(`vgpa_cli/data/pretrained/`; its meta.json names the run it came from).")]
PerceptionOption = Annotated[str, typer.Option(
    "--perception", help="Where fruit positions come from: state or camera.")]
DetectorOption = Annotated[str, typer.Option(
    "--detector", help="Camera detector: color, mask or yolo.")]
WeightsOption = Annotated[Path | None, typer.Option(
    "--weights", help="YOLO weights file (with --detector yolo).")]
WorldOption = Annotated[str | None, typer.Option(
    "--world", help="The world to run in: a JSON/TOML file whose [world] table overrides "
    "WorldConfig fields, or 'default'. Default: a run's own world (the one it trained in); "
    "the default world for a baseline.")]
CalibrateOption = Annotated[str | None, typer.Option(
    "--calibrate", help="How the camera knows its pose: none (the nominal calibration) or "
    "cup (it calibrates itself from the robot's cup and the gutter at each trial's start; "
    "needs --perception camera). Default: the world's own perception.calibrate (none unless "
    "a run trained with it).")]
ShiftOption = Annotated[str | None, typer.Option(
    "--shift", help="A domain shift every trial's world is drawn from: a built-in name "
    "(fruit-size, fruit-mass, stem, camera-pose, depth-noise, lighting, all; `vgpa shifts "
    "list`) or a TOML file of the same keys; none by default. Trial k of scene s draws the "
    "same world for every method.")]
WorkersOption = Annotated[int, typer.Option(
    "--workers", min=0, help="Run the trials in this many worker processes (0: one per core; "
    "VGPA_WORKERS overrides). Every trial keeps its own seed: the outcomes are the same for "
    "any number.")]
PurposeOption = Annotated[str | None, typer.Option(
    "--purpose", help="What this evaluation is made to choose (a seed, an arm, a setting), "
    "stored with it: a choice is a record. A choosing purpose starts with 'choose' (e.g. "
    "'choose seed: vgpa-ibrl') and refuses a held-out suite. Leave it out, or start it "
    "otherwise ('report: …'), for an evaluation that reports.")]


def print_settings(rows: list[tuple[str, Any, str]], title: str) -> None:
    """The settings that differ from the plain defaults, each with the layer it came from
    (`training.methods.differences`): what `vgpa train` prints before it starts and
    `vgpa runs show` for a stored run."""
    import json

    from rich import box
    from rich.table import Table

    if not rows:
        console.print(f"{title}: none (the plain defaults)")
        return
    console.print(f"{title}:", markup=False, highlight=False)
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    for col in ("setting", "value", "from"):
        table.add_column(col, overflow="fold")
    for key, value, source in rows:
        table.add_row(key, json.dumps(value, ensure_ascii=False), source)
    console.print(table, markup=False, highlight=False)


def check_perception(perception: str, detector: str) -> None:
    """One-line errors for an unknown perception or detector."""
    from vgpa_cli.evaluation.perception import DETECTORS, PERCEPTIONS

    if perception not in PERCEPTIONS:
        fail(f"unknown perception '{perception}' (state or camera)")
    if detector not in DETECTORS:
        fail(f"unknown detector '{detector}' ({', '.join(DETECTORS)})")


def check_config(source: str | None, what: str = "--config") -> None:
    """A config given as a file (not inline JSON) must be a readable file."""
    if source is not None and not source.lstrip().startswith("{"):
        check_in_file(source, what)


def is_tty() -> bool:
    return sys.stdout.isatty()
