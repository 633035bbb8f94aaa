"""`vgpa demos`: the oracle's and the scripted controllers' trials as demonstration data.

Examples:
    vgpa demos --suite scenarios/train --out runs/demos/train.npz
    vgpa demos --suite scenarios/train --out runs/demos/oracle.npz --controllers oracle --trials 1
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vgpa_cli.cli._common import console, is_tty
from vgpa_cli.paths import check_out_file


def demos_command(
    suite: Annotated[Path, typer.Option("--suite", help="Training scenario folder (the test "
                                        "split is refused).")] = Path("scenarios/train"),
    out: Annotated[Path, typer.Option("--out", help="The .npz file to write.")]
    = Path("runs/demos/train.npz"),
    controllers: Annotated[str, typer.Option(
        "--controllers", help="Comma list of demonstrators: oracle, scripted-push, direct.")]
    = "oracle,scripted-push",
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trials per scene.")] = 3,
    perception: Annotated[str, typer.Option(
        "--perception", help="What the recorded observations see: noisy (what training "
        "sees, default), state or camera.")] = "noisy",
) -> None:
    """Record demonstrations: per step the observation as the policy sees it, the action,
    the option label (push / grasp), whether the option's sub-goal was reached, and the
    trial's outcome, into one .npz (its `meta` names the layout).

    Example: vgpa demos --suite scenarios/train --out runs/demos/train.npz
    """
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
    from vgpa_cli.envs.observers import make_observer
    from vgpa_cli.errors import VgpaError
    from vgpa_cli.evaluation.demos import record_demos, write_demos
    from vgpa_cli.evaluation.protocol import _progress
    from vgpa_cli.scenarios.io import load_suite

    if perception not in ("noisy", "state", "camera"):
        raise VgpaError(f"unknown perception '{perception}' (noisy, state or camera)")
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    check_out_file(out)
    scenarios = load_suite(suite)
    env = StrawberryHarvestEnv(scenarios=scenarios, observer=make_observer(perception))
    try:
        with _progress(is_tty(), "demonstrations", len(names) * len(scenarios) * trials) as adv:
            arrays = record_demos(scenarios, names, trials, env,
                                  on_trial=lambda _name, r: adv(r))
    finally:
        env.close()
    path = write_demos(arrays, out, {"suite": str(suite), "perception": perception,
                                     "trials": trials, "controllers": names})
    for name in names:
        sel = arrays["trial_controller"] == name
        console.print(f"{name}: {int(arrays['trial_success'][sel].sum())}/{int(sel.sum())} "
                      "trials harvested")
    console.print(f"wrote {path} ({len(arrays['action'])} steps)")
