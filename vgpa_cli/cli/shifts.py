"""`vgpa shifts`: the named domain shifts — what each varies, and what a trial draws.

Examples:
    vgpa shifts list
    vgpa shifts show stem
    vgpa shifts show camera-pose --seed 7
    vgpa shifts show my-shift.toml --seed 3 --json

A shift is a TOML file (`vgpa_cli/data/shifts/`; the format is in `vgpa_cli.sim.shift`);
`show` validates a user's own file and prints its ranges and the sample a trial with that
reset seed draws.
"""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table

from vgpa_cli.cli._common import console
from vgpa_cli.sim.shift import KEYS, NO_SHIFT, SAMPLE_FIELD, built_in_shifts, load_shift

app = typer.Typer(help="Named domain shifts (robustness): list them, validate and sample one.",
                  no_args_is_help=True,
                  rich_markup_mode="markdown")


@app.command("list")
def list_command() -> None:
    """The built-in shifts and what each varies.

    Example: vgpa shifts list
    """
    table = Table("name", "varies", "ranges")
    for s in built_in_shifts():
        table.add_row(s.name, s.description, s.summary().replace("; ", "\n"))
    console.print(table)
    console.print(f"`{NO_SHIFT}` is no shift; a TOML file with the same keys is a shift too "
                  "(vgpa shifts show FILE validates it).")


@app.command("show")
def show_command(
    shift: Annotated[str, typer.Argument(help="A built-in shift name or a TOML file.")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="The trial's reset seed: the "
                                      "same seed draws the same world.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the sample as JSON only.")]
    = False,
) -> None:
    """Validate a shift, print its ranges and the sample drawn for reset seed SEED.

    Example: vgpa shifts show stem --seed 7

    Example: vgpa shifts show my-shift.toml
    """
    s = load_shift(shift)
    if s is None:
        console.print("no shift: the world as the scenario and the config say")
        return
    sample = s.sample(seed)
    if as_json:
        typer.echo(json.dumps(sample.to_dict()))
        return
    console.print(f"[bold]{s.name}[/bold] ({s.source}): {s.description or 'no description'}")
    table = Table("key", "range", "unit", f"seed {seed} draws")
    drawn = sample.to_dict()
    for key, r in s.ranges.items():
        section, name = key.split(".")
        value = drawn[SAMPLE_FIELD[key]]
        shown = (", ".join(f"{v:.4g}" for v in value) if isinstance(value, list)
                 else f"{value:.4g}")
        table.add_row(key, r.text(), KEYS[section][name].unit, shown)
    console.print(table)
    console.print("(light.direction_offset draws the light's resolved direction; --json prints "
                  "the whole sample)" if "light.direction_offset" in s.ranges
                  else "(--json prints the whole sample)")
