"""`vgpa eval`: run a method on every scene × trial of a suite into the results database.

Examples:
    vgpa eval --baseline direct --suite scenarios/test --trials 3 --perception camera
    vgpa eval --baseline scripted-push --perception state --db sqlite:///runs/vgpa.db
    vgpa eval --run 3 --suite scenarios/test --perception camera --detector color
    vgpa eval --run 3 --world default          # not the run's own world: the default one
    vgpa eval --baseline direct --perception camera --shift camera-pose
    vgpa eval --run 3 --perception camera --shift my-shift.toml   # a shift file of your own
    vgpa eval --pretrained --perception camera --shift camera-pose --calibrate cup
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.markup import escape

from vgpa_cli.cli._common import (
    BaselineOption, CalibrateOption, DbOption, DetectorOption, PerceptionOption,
    PretrainedOption, PurposeOption, ShiftOption, WeightsOption, WorkersOption, WorldOption,
    check_perception, console, fail, is_tty,
)
from vgpa_cli.paths import check_in_file
from vgpa_cli.training.methods import (
    BASELINE, BASELINE_NAMES, controller_for_run, method, run_label,
)

__all__ = ["BASELINE_NAMES", "check_calibrate", "check_choices", "eval_command",
           "make_controller"]


def check_choices(baseline: str | None, run: int | None, perception: str,
                  detector: str, pretrained: bool = False) -> None:
    """One-line errors for a bad method choice, perception or detector."""
    if sum((baseline is not None, run is not None, pretrained)) != 1:
        fail("give exactly one of --baseline NAME, --run RUN_ID or --pretrained")
    if baseline is not None:
        method(baseline, BASELINE)
    check_perception(perception, detector)


def make_controller(store, baseline: str | None, run: int | None, world: str | None = None,
                    pretrained: bool = False):
    """(controller, method name, world) of a baseline, a trained run's agent or the shipped
    policy. The world is `--world`'s if given, else the run's own (the one it trained in),
    else the default."""
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.training.config import read_config, resolve_world

    chosen: WorldConfig | None = None
    if world == "default":
        chosen = WorldConfig()
    elif world is not None:
        file = read_config(check_in_file(world, "--world"))  # (render: checked only here)
        if file.train:
            fail(f"--world {world}: only its [world] table is read, but it sets "
                 f"{', '.join(sorted(file.train))}")
        chosen = resolve_world(file.world)
    if run is not None:
        record = store.get_run(run)
        return (controller_for_run(record), run_label(record),
                chosen or WorldConfig.from_dict(record.world_config))
    if pretrained:
        from vgpa_cli.methods.vgpa.pretrained import load_pretrained
        from vgpa_cli.evaluation.protocol import pretrained_name

        shipped = load_pretrained()
        controller = shipped.controller()
        controller.name = pretrained_name(shipped.method)
        return controller, controller.name, chosen or shipped.world
    return method(baseline, BASELINE).controller(), baseline, chosen or WorldConfig()


def eval_command(
    baseline: BaselineOption = None,
    run: Annotated[int | None, typer.Option(
        "--run", help="Evaluate the trained agent of this run id instead.")] = None,
    pretrained: PretrainedOption = False,
    suite: Annotated[Path, typer.Option("--suite", help="Folder of scenario .json files.")]
    = Path("scenarios/test"),
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trials per scene.")] = 3,
    perception: PerceptionOption = "state",
    detector: DetectorOption = "color",
    weights: WeightsOption = None,
    world: WorldOption = None,
    shift: ShiftOption = None,
    calibrate: CalibrateOption = None,
    workers: WorkersOption = 0,
    purpose: PurposeOption = None,
    db: DbOption = None,
) -> None:
    """Evaluate a baseline (or a trained run) on a suite: every scene × trial, one row each.

    Every method meets the identical world and noise in scene s, trial k. A trained run is
    evaluated in the world it trained in unless --world says otherwise. Harvest time is
    simulated time plus measured compute (perception + decision) time. The evaluation is
    recorded with the suite's content hash, so Table I never mixes it with another suite's.
    Under --shift every trial draws its world from the shift (the same draw for every
    method); the evaluation records the shift's name (a built-in's, or a file's stem @ the
    digest of its ranges) and its resolved ranges, each trial its draw, and Table I gives it
    a row of its own.

    --calibrate cup makes the camera calibrate itself at every trial's start: the cup's
    pose is known from the arm, the gutter's as built, and their depth points are registered
    against that geometry; perception then back-projects through the corrected pose. A fit
    that is poor (the cup out of view, too few points agree) keeps the nominal pose; each
    trial records what its calibration found, and the summary counts the fallbacks.

    --pretrained evaluates the policy shipped with the package exactly like a run, in the
    world it trained in, as `<method>[pretrained]`; its meta.json names the run, its code
    version and its test row, which `vgpa eval --pretrained --suite scenarios/test --trials
    3 --perception camera` reproduces.

    Example: vgpa eval --baseline direct --suite scenarios/test --trials 3 --perception camera

    Example: vgpa eval --baseline scripted-push --perception camera --shift lighting

    Example: vgpa eval --pretrained --perception camera

    Example: vgpa eval --pretrained --perception camera --shift camera-pose --calibrate cup

    Example: vgpa eval --run 3 --suite scenarios/val --workers 2 --purpose "choose seed: vgpa-ibrl"
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.protocol import evaluate
    from vgpa_cli.evaluation.shifts import resolve_shift
    from vgpa_cli.reports.table1 import level_summary
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import refuse_choice_on_held_out

    check_choices(baseline, run, perception, detector, pretrained)
    check_calibrate(calibrate, perception)
    if weights is not None:
        check_in_file(weights, "--weights")
    if world not in (None, "default"):
        check_in_file(world, "--world")
    spec = resolve_shift(shift)  # a bad name or file: one line, before any work
    if spec.sensor_only and perception == "state":
        console.print(f"note: '{spec.name}' shifts only the camera, depth or light, which act "
                      "on rendered frames: under --perception state no policy sees it",
                      markup=False, highlight=False)
    scenarios = load_suite(suite)
    refuse_choice_on_held_out(scenarios, purpose)  # before any world is built
    store = Store(db)
    controller, name, run_world = make_controller(store, baseline, run, world, pretrained)
    run_world = run_world.with_calibration(calibrate)
    from vgpa_cli.evaluation.perception import make_env

    env = make_env(scenarios, perception, detector, weights, run_world, spec.shift)
    done: list[int] = []
    try:
        eval_id = evaluate(controller, scenarios, trials, perception, store, name,
                           run_id=run, suite=str(suite), detector=detector, progress=is_tty(),
                           env=env, on_trial=lambda r: done.append(r.success),
                           weights=weights, shift=spec, workers=workers, purpose=purpose)
    except KeyboardInterrupt:
        console.print(f"interrupted: the {len(done)} trials written so far are kept "
                      "(the evaluation stays unfinished and out of Table I)")
        raise typer.Exit(130) from None
    finally:
        env.close()
    summary = level_summary(store.trials_frame([eval_id]))
    shifted = f", shift {spec.name}" if spec.name else ""
    if perception == "camera" and run_world.perception.calibrate != "none":
        shifted += f", calibrate {run_world.perception.label()}"
    table = Table(title=f"evaluation {eval_id}: {escape(name)} on {escape(str(suite))} "
                        f"({perception}{shifted}, "
                        f"{trials} trials/scene)")
    for col in ("level", "trials", "success %", "95 % CI", "mean harvest time (s)"):
        table.add_column(col, justify="left" if col == "level" else "right")
    for r in summary.itertuples():
        time_s = "–" if r.mean_harvest_time_s != r.mean_harvest_time_s else \
            f"{r.mean_harvest_time_s:.2f}"
        table.add_row(r.level, str(r.trials), f"{100 * r.success_rate:.1f}",
                      f"[{100 * r.ci_low:.1f}, {100 * r.ci_high:.1f}]", time_s)
    console.print(table)
    trials_frame = store.trials_frame([eval_id])
    reasons = trials_frame["failure_reason"].dropna().value_counts()
    if len(reasons):
        console.print("failures: " + ", ".join(f"{k} {v}" for k, v in reasons.items()))
    if perception == "camera" and run_world.perception.calibrate != "none":
        console.print(calibration_summary(trials_frame["calibration"]), markup=False,
                      highlight=False)


def check_calibrate(calibrate: str | None, perception: str) -> None:
    """One-line errors for a bad --calibrate."""
    from vgpa_cli.config import CALIBRATIONS

    if calibrate is None:
        return
    if calibrate not in CALIBRATIONS:
        fail(f"unknown --calibrate '{calibrate}' (choose from {', '.join(CALIBRATIONS)})")
    if calibrate != "none" and perception != "camera":
        fail(f"--calibrate {calibrate} calibrates the camera: it needs --perception camera")


def calibration_summary(records) -> str:
    """`calibration: 180 trials, 178 fitted (median residual 0.08 mm, correction 21.3 mm /
    2.6°), 2 kept the nominal pose (cup_out_of_view 2)`."""
    import json
    import statistics

    recs = [json.loads(r) for r in records if isinstance(r, str)]
    ok = [r for r in recs if r.get("ok")]
    line = f"calibration: {len(recs)} trials, {len(ok)} fitted"
    if ok:
        med = {k: statistics.median(r[k] for r in ok if r.get(k) is not None)
               for k in ("rms_mm", "correction_mm", "correction_deg", "ms")}
        line += (f" (median residual {med['rms_mm']:.2f} mm, correction {med['correction_mm']:.1f}"
                 f" mm / {med['correction_deg']:.2f}°, {med['ms']:.0f} ms)")
    failed = [r for r in recs if not r.get("ok")]
    if failed:
        why: dict[str, int] = {}
        for r in failed:
            why[r.get("reason") or "?"] = why.get(r.get("reason") or "?", 0) + 1
        line += (f", {len(failed)} kept the nominal pose ("
                 + ", ".join(f"{k} {v}" for k, v in sorted(why.items())) + ")")
    return line
