"""`vgpa scenarios`: generate, list and render scenario suites.

Examples:
    vgpa scenarios gen --out scenarios/ --seed 0
    vgpa scenarios list scenarios/test
    vgpa scenarios show scenarios/test/test-dense-000.json --png reports/dense-000.png
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vgpa_cli.cli._common import console
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.generator import generate_suites
from vgpa_cli.scenarios.io import load_scenario, load_suite, write_scenario

app = typer.Typer(help="Generate, list and render scenario suites.", no_args_is_help=True)


@app.command("gen")
def gen(
    out: Annotated[Path, typer.Option("--out", help="Folder to write train/ and test/ into.")]
    = Path("scenarios"),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Suite seed: same seed, same bytes.")]
    = 0,
) -> None:
    """Write the training suite (100) and the held-out test suite (60, 20 per level).

    Example: vgpa scenarios gen --out scenarios/ --seed 0
    """
    suites = generate_suites(seed)
    for name, scenarios in suites.items():
        folder = out / name
        if folder.is_dir():  # a stale file of an older generation must not join the suite
            for old in folder.glob("*.json"):
                old.unlink()
        for s in scenarios:
            write_scenario(s, folder)
    table = Table(title=f"scenarios written to {out}/ (seed {seed})")
    table.add_column("suite")
    for lvl in ("slight", "moderate", "dense"):
        table.add_column(lvl, justify="right")
    table.add_column("total", justify="right")
    for name, scenarios in suites.items():
        c = Counter(s.level for s in scenarios)
        table.add_row(name, str(c["slight"]), str(c["moderate"]), str(c["dense"]),
                      str(len(scenarios)))
    console.print(table)


@app.command("list")
def list_(
    suite: Annotated[Path, typer.Argument(help="A folder of scenario .json files.")],
) -> None:
    """Print a table of a suite's scenarios: id, level, obstacle count.

    Example: vgpa scenarios list scenarios/test
    """
    scenarios = load_suite(suite)
    table = Table(title=f"{suite} — {len(scenarios)} scenarios")
    table.add_column("id")
    table.add_column("level")
    table.add_column("obstacles", justify="right")
    for s in scenarios:
        table.add_row(s.id, s.level, str(len(s.obstacles)))
    console.print(table)


@app.command("show")
def show(
    file: Annotated[Path, typer.Argument(help="A scenario .json file.")],
    png: Annotated[Path, typer.Option("--png", help="Where to write the picture.")],
    detector: Annotated[str, typer.Option(
        "--detector", help="Perception overlay: color (default), mask (ground truth) or yolo.")]
    = "color",
    weights: Annotated[str | None, typer.Option("--weights", help="Detector weights (yolo).")]
    = None,
    overlay: Annotated[bool, typer.Option(
        "--overlay/--no-overlay", help="Draw boxes, classes, 3-D centres and the ROI.")] = True,
) -> None:
    """Render a scenario: robot-camera RGB with the perception overlay (boxes, classes,
    estimated 3-D centres projected back, the ROI and the vision-guided option), depth and a
    side view, into one PNG.

    Example: vgpa scenarios show scenarios/test/test-dense-000.json --png dense.png
    """
    from vgpa_cli.perception.detectors import DETECTORS
    from vgpa_cli.reports.scene_figure import perception_overlay, render_scenario_png

    if detector not in DETECTORS:
        raise VgpaError(f"unknown detector '{detector}' (choose from {', '.join(DETECTORS)})")
    scenario = load_scenario(file)
    draw = perception_overlay(detector, weights) if overlay else None
    out = render_scenario_png(scenario, png, overlay=draw)
    console.print(f"wrote {out}")


def copy_suite(src: Path, dst: Path) -> None:  # used by tests and demos to make small suites
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.glob("*.json")):
        shutil.copy(f, dst / f.name)
