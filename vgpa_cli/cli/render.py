"""`vgpa render`: one evaluation trial as an episode GIF (robot camera + side view).

Examples:
    vgpa render --run 2 --scenario scenarios/test/test-dense-000.json --out reports/episodes/dense.gif
    vgpa render --baseline scripted-push --scenario scenarios/test/test-moderate-003.json --trial 1
    vgpa render --run 2 --scenario scenarios/test/test-slight-000.json --perception camera --every 1
    vgpa render --run 2 --scenario scenarios/test/test-dense-000.json --schedule vision
    vgpa render --pretrained --scenario scenarios/test/test-dense-000.json
    vgpa render --baseline direct --scenario scenarios/test/test-dense-000.json \
        --perception camera --shift camera-pose
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vgpa_cli.cli._common import (
    BaselineOption, DbOption, DetectorOption, PerceptionOption, PretrainedOption, ShiftOption,
    WeightsOption, WorldOption, console, fail,
)
from vgpa_cli.cli.eval import check_choices, make_controller
from vgpa_cli.paths import check_out_file


def render_command(
    scenario: Annotated[Path, typer.Option("--scenario", help="A scenario .json file.")],
    baseline: BaselineOption = None,
    run: Annotated[int | None, typer.Option(
        "--run", help="Render the trained agent of this run id instead.")] = None,
    pretrained: PretrainedOption = False,
    trial: Annotated[int, typer.Option(
        "--trial", min=0, help="Trial index k: the same world and noise as Table I's trial k.")]
    = 0,
    perception: PerceptionOption = "state",
    detector: DetectorOption = "color",
    weights: WeightsOption = None,
    world: WorldOption = None,
    shift: ShiftOption = None,
    schedule: Annotated[str, typer.Option(
        "--schedule", help="Where a VGPA run's options come from: policy (π^H), vision "
        "(the vision-guided module) or grasp (grasp only) — a diagnosis.")] = "policy",
    every: Annotated[int, typer.Option("--every", min=1, help="Keep every N-th step as a frame.")]
    = 2,
    fps: Annotated[float, typer.Option("--fps", min=0.5, help="Frames per second of the GIF.")]
    = 10.0,
    out: Annotated[Path | None, typer.Option(
        "--out", help="GIF path (default `reports/episodes/<run or baseline>-<scenario>-t<k>.gif`).")]
    = None,
    db: DbOption = None,
) -> None:
    """Run one trial of a baseline or a trained run and write it as an episode GIF.

    The trial is the evaluation's own (scene s, trial k: the identical world and noise), so
    the GIF shows what a Table I row counted. Left: the robot camera; right: a side view
    from +x; the caption gives the step, the option running and, at the end, the outcome.
    Nothing is written to the results database. With --shift the trial is the shifted
    evaluation's own trial k (the same draw).

    Example: vgpa render --run 2 --scenario scenarios/test/test-dense-000.json --out dense.gif

    Example: vgpa render --baseline direct --scenario scenarios/test/test-dense-000.json --shift all
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.perception import make_env
    from vgpa_cli.evaluation.shifts import resolve_shift
    from vgpa_cli.reports.episode_gif import record_episode_gif
    from vgpa_cli.scenarios.io import load_scenario

    from vgpa_cli.policy.controller import SCHEDULES

    check_choices(baseline, run, perception, detector, pretrained)
    if schedule not in SCHEDULES:
        fail(f"unknown schedule '{schedule}' ({', '.join(SCHEDULES)})")
    spec = resolve_shift(shift)
    scen = load_scenario(scenario)
    controller, method, run_world = make_controller(Store(db, create=False) if run is not None
                                                    else None,
                                                    baseline, run, world, pretrained)
    if schedule != "policy":
        if not hasattr(controller, "schedule"):
            fail(f"--schedule applies to the option hierarchy's runs, not to '{method}'")
        controller.schedule = schedule
        method = f"{method} ({schedule} options)"
    stem = (f"run{run}-{controller.name}" if run is not None else "pretrained" if pretrained
            else str(baseline))
    stem += "" if schedule == "policy" else f"-{schedule}"
    stem += f"-{spec.name.replace('@', '-')}" if spec.name else ""
    if spec.name:
        method = f"{method} [shift {spec.name}]"
    target = check_out_file(out or Path("reports/episodes") / f"{stem}-{scen.id}-t{trial}.gif")
    env = make_env([scen], perception, detector, weights, run_world, spec.shift)
    try:
        with console.status(f"rendering {method} on {scen.id}, trial {trial} …"):
            gif = record_episode_gif(env, controller, scen, trial, target, method,
                                     every=every, fps=fps)
    finally:
        env.close()
    r = gif.result
    outcome = "harvested" if r.success else f"failed: {r.failure_reason}"
    console.print(f"wrote {gif.path} ({gif.frames} frames): {outcome} after {r.steps} steps, "
                  f"{r.sim_time_s:.1f} s simulated")
