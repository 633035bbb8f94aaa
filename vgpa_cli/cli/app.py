"""The `vgpa` command: the root only wires the command groups together.

Examples:
    vgpa scenarios gen --out scenarios/ --seed 0
    vgpa scenarios ladder --out scenarios/ladder --seed 0
    vgpa scenarios show scenarios/test/test-dense-000.json --png dense.png
    vgpa train --method vgpa --preset smoke --seed 0 --scenarios scenarios/train
    vgpa eval --baseline direct --suite scenarios/test --trials 3 --perception camera
    vgpa compare run:3 baseline:scripted-push --suite scenarios/val
    vgpa render --run 2 --scenario scenarios/test/test-dense-000.json
    vgpa report --out reports/
    vgpa results add --db sqlite:///runs/vgpa.db --run 3
    vgpa demos --suite scenarios/train --out runs/demos/train.npz
    vgpa runs list
    vgpa shifts show camera-pose --seed 7
    vgpa export --run 3 --out exports/run3
    vgpa ship --method vgpa-ibrl --dry-run
"""

from __future__ import annotations

import typer

from vgpa_cli.cli import compare as compare_cli
from vgpa_cli.cli import demos as demos_cli
from vgpa_cli.cli import detector, scenarios
from vgpa_cli.cli import eval as eval_cli
from vgpa_cli.cli import export as export_cli
from vgpa_cli.cli import ladder as ladder_cli
from vgpa_cli.cli import render as render_cli
from vgpa_cli.cli import report as report_cli
from vgpa_cli.cli import results as results_cli
from vgpa_cli.cli import runs as runs_cli
from vgpa_cli.cli import shifts as shifts_cli
from vgpa_cli.cli import ship as ship_cli
from vgpa_cli.cli import sweep as sweep_cli
from vgpa_cli.cli import train as train_cli
from vgpa_cli.version import __version__
from vgpa_cli.cli._common import VgpaGroup

app = typer.Typer(
    name="vgpa", cls=VgpaGroup, no_args_is_help=True, add_completion=False,
    rich_markup_mode="markdown",
    help="Experiment manager for learning obstacle separation and strawberry harvesting "
         "in clusters (VGPA).",
)
scenarios.app.command("ladder")(ladder_cli.ladder_command)  # its own module: it reuses gen's
app.add_typer(scenarios.app, name="scenarios")
app.command("train")(train_cli.train)
app.command("eval")(eval_cli.eval_command)
app.command("ship")(ship_cli.ship_command)
app.command("compare")(compare_cli.compare_command)
app.command("render")(render_cli.render_command)
app.command("report")(report_cli.report_command)
app.add_typer(runs_cli.app, name="runs")
app.add_typer(results_cli.app, name="results")
app.command("sweep")(sweep_cli.sweep_command)
app.add_typer(detector.app, name="detector")
app.command("demos")(demos_cli.demos_command)
app.add_typer(shifts_cli.app, name="shifts")
app.command("export")(export_cli.export_command)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vgpa {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """vgpa — scenarios, training, evaluation and reports for VGPA."""


def main() -> None:
    app()


if __name__ == "__main__":
    main()
