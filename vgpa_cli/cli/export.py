"""`vgpa export`: a trained VGPA hierarchy as ONNX files a robot controller can call.

Examples:
    vgpa export --run 3 --out exports/run3            # 3 .onnx files, interface.json, README.md
    vgpa export --pretrained --out exports/shipped    # the policy shipped with the package
    vgpa export --run 3 --ship --out vgpa_cli/data/pretrained   # make the shipped policy from run 3
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vgpa_cli.cli._common import DbOption, console, fail
from vgpa_cli.paths import check_out_dir


def export_command(
    out: Annotated[Path, typer.Option("--out", help="The folder to write into (created).")],
    run: Annotated[int | None, typer.Option(
        "--run", help="Export the trained hierarchy of this run id (its last checkpoint).")]
    = None,
    pretrained: Annotated[bool, typer.Option(
        "--pretrained", help="Export the policy shipped with the package instead "
        "(vgpa_cli/data/pretrained/).")] = False,
    ship: Annotated[bool, typer.Option(
        "--ship", help="With --run: write the run's policy files (no replay buffers), config, "
        "world and measured figures in the shipped-policy layout instead of ONNX.")] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="With --ship: replace a shipped policy already in --out.")] = False,
    db: DbOption = None,
) -> None:
    """Export π^H's option values, π_push and π_grasp as ONNX, with interface.json.

    The networks take the observation in env units (metres, radians; the fixed input scales
    are inside the graphs) and the goal; interface.json says what every input slot is (unit,
    frame), the goal vectors, the action's meaning and limits (10 mm / 3° per step), the
    control rate, the option caps, their termination tests and, for a run trained with
    initiation sets, when each option may be chosen; README.md gives the control loop. The
    export is checked against torch with onnxruntime on 1,000 random inputs: every output
    within |a − b| ≤ atol + rtol·|b| (float32's rounding, both in interface.json) and π^H's
    option the same on every one (needs the `export` extra of the package). Only VGPA's
    hierarchy (vgpa, no-vg, no-paes, vgpa-demo, vgpa-dagger, vgpa-dagger-ft, vgpa-ibrl) is
    exportable.

    Example: vgpa export --run 3 --out exports/run3

    Example: vgpa export --pretrained --out exports/shipped

    Example: vgpa export --run 3 --ship --out vgpa_cli/data/pretrained
    """
    from vgpa_cli.methods.vgpa.pretrained import load_pretrained

    if (run is None) == (not pretrained):
        fail("give exactly one of --run RUN_ID or --pretrained")
    if ship and run is None:
        fail("--ship makes the shipped policy from a run: give --run RUN_ID")
    if force and not ship:
        fail("--force only applies to --ship")
    check_out_dir(out)
    if ship:
        from vgpa_cli.db.store import Store
        from vgpa_cli.export.ship import ship_run

        store = Store(db, create=False)
        written = ship_run(store.get_run(run), out, store=store, force=force)
        console.print(f"shipped run {run} into {out}: "
                      + ", ".join(str(p.relative_to(out)) for p in written))
        return
    from vgpa_cli.export import networks as N
    from vgpa_cli.export.bundle import export_policy, policy_of_run

    if pretrained:
        policy = load_pretrained()
    else:
        from vgpa_cli.db.store import Store

        policy = policy_of_run(Store(db, create=False).get_run(run))
    result = export_policy(policy, out)
    for name, path in result.files.items():
        console.print(f"{name:>9}  {path}")
    c = result.check
    console.print(f"onnxruntime vs torch on {c.inputs} inputs, |a − b| ≤ {N.ATOL:.2g} + "
                  f"{N.RTOL:.2g}·|b|: " + ", ".join(
                      f"{k} max {c.max_abs_error[k]:.2g} ({c.allowance_used[k]:.0%} of it)"
                      for k in c.max_abs_error)
                  + f"; the same option on {c.same_option} of {c.inputs}", markup=False,
                  highlight=False)
