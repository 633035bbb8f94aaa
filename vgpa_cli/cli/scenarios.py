"""`vgpa scenarios`: generate, list and render scenario suites.

Examples:
    vgpa scenarios gen --out scenarios/ --seed 0 --package-held-out
    vgpa scenarios ladder --out scenarios/ladder --seed 0 --package-held-out
    vgpa scenarios certify scenarios/test --trials 3
    vgpa scenarios list scenarios/test
    vgpa scenarios show scenarios/test/test-dense-000.json --png reports/dense-000.png
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vgpa_cli.cli._common import console, is_tty
from vgpa_cli.errors import VgpaError
from vgpa_cli.paths import check_out_dir, check_out_file
from vgpa_cli.scenarios.generator import GeneratorConfig, generate_suites
from vgpa_cli.scenarios.io import (
    load_scenario, load_suite, suite_files, write_scenario, write_scenario_file,
)
from vgpa_cli.scenarios.model import LEVELS, Scenario
from vgpa_cli.suites import (
    HELD_OUT, HELD_OUT_DATA, HELD_OUT_ENV, MANIFEST, NEAR, content_manifest,
    held_out_data_path, held_out_document, near_duplicates, packaged_file, scene_hash,
)

app = typer.Typer(help="Generate, list and render scenario suites.", no_args_is_help=True,
                  rich_markup_mode="markdown")


@contextmanager
def _bar(label: str, total: int) -> Iterator[Callable[[Scenario], None]]:
    """A rich progress bar advanced once per scenario (silent when not on a terminal)."""
    if not is_tty():
        yield lambda s: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
    from rich.progress import TimeElapsedColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[last]}"), TimeElapsedColumn(),
                  TimeRemainingColumn(), console=console) as bar:
        task = bar.add_task(label, total=total, last="")
        yield lambda s: bar.update(task, advance=1, last=s.id)


@app.command("gen")
def gen(
    out: Annotated[Path, typer.Option("--out", help="Folder to write train/, val/ and test/ "
                                      "into.")]
    = Path("scenarios"),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Suite seed: same seed, same bytes.")]
    = 0,
    certify: Annotated[bool, typer.Option(
        "--certify/--no-certify", help="Keep only scenes the oracle solves at every trial "
        "start (default), redrawing the others; --no-certify skips the oracle (fast, for "
        "trying generator settings; the files carry no certificate).")] = True,
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trial starts certified per "
                                        "scene (the evaluation protocol's trial seeds).")] = 3,
    package_held_out: Annotated[bool, typer.Option(
        "--package-held-out", help="Also make this test split the package's held-out scenes "
        "(vgpa_cli/data/held_out.json), refused for training from any folder: for the "
        "committed suites only (--out scenarios --seed 0).")] = False,
) -> None:
    """Write the training suite (100), the validation split (150, 50 per level) and the
    held-out test suite (60, 20 per level).

    Every draw is certified by the privileged oracle at each of its trial starts; a draw no
    plan solves is redrawn, and DIR/manifest.json records per suite and level how many were
    drawn and rejected, and each split's scene content hashes: what learns or chooses
    refuses a held-out scene by its content, whatever its file is called.

    The package carries the committed test split's scenes, so they are refused from any
    folder; only --package-held-out replaces them, since a suite generated to try settings
    must not quietly unguard the scenes the record's test rows were measured on.

    Example: vgpa scenarios gen --out scenarios/ --seed 0 --package-held-out
    """
    from vgpa_cli.evaluation.certify import Certifier

    cfg = GeneratorConfig()
    for folder in (out, *(out / name for name in cfg.counts())):  # before minutes of work
        check_out_dir(folder)
    check_out_file(out / MANIFEST)
    if package_held_out:
        check_out_file(held_out_data_path(), "--package-held-out")
    certifier = Certifier(trials) if certify else None
    manifest: dict = {}
    try:
        with _bar("generating", sum(cfg.counts().values())) as advance:
            suites = generate_suites(seed, cfg, certify=certifier, manifest=manifest,
                                     on_scene=advance)
    finally:
        if certifier is not None:
            certifier.close()
    for name, scenarios in suites.items():
        folder = out / name
        if folder.is_dir():  # a stale file of an older generation must not join the suite
            for old in folder.glob("*.json"):
                old.unlink()
        for s in scenarios:
            write_scenario(s, folder)
    overlap = _shared_content(suites)
    if overlap:
        raise VgpaError(f"the generated splits share a scene's content ({overlap}): they "
                        "must be disjoint")
    # without certificates the counts say nothing of the oracle; the content always counts
    doc = {**(manifest if certify else {}), "content": content_manifest(suites)}
    _write_json(out / MANIFEST, doc)
    if package_held_out:
        _write_json(held_out_data_path(), held_out_document(suites[HELD_OUT]))
        console.print(f"the package's held-out scenes are now {out / HELD_OUT}'s "
                      f"({held_out_data_path()})")
    elif not _is_packaged(suites[HELD_OUT]):
        console.print(f"note: {out / HELD_OUT} is not the package's held-out split; training "
                      f"refuses its scenes when {out}/{MANIFEST} is known (beside the suite "
                      f"read, or in ${HELD_OUT_ENV}), and the package's test scenes always")
    table = Table(title=f"scenarios written to {out}/ (seed {seed}"
                        f"{', certified' if certify else ', not certified'})")
    table.add_column("suite")
    for lvl in LEVELS:
        table.add_column(lvl, justify="right")
    table.add_column("total", justify="right")
    for name, scenarios in suites.items():
        c = Counter(s.level for s in scenarios)
        cells = [str(c[lvl]) + (f" ({manifest[name][lvl]['rejected']} of "
                                f"{manifest[name][lvl]['drawn']} draws rejected)"
                                if certify else "") for lvl in LEVELS]
        table.add_row(name, *cells, str(len(scenarios)))
    console.print(table)


def _shared_content(suites: dict[str, list[Scenario]]) -> str:
    """'' if no two splits hold a scene of the same content, nor a scene near a held-out one
    (`near_duplicates`: the guard would refuse it), else the first pair found."""
    seen: dict[str, str] = {}
    for name, scenes in suites.items():
        for s in scenes:
            h = scene_hash(s)
            if h in seen and seen[h].split("/")[0] != name:
                return f"{seen[h]} and {name}/{s.id}"
            seen[h] = f"{name}/{s.id}"
    others = [s for name, scenes in suites.items() if name != HELD_OUT for s in scenes]
    for s, near in zip(others, near_duplicates(others, suites.get(HELD_OUT, []))):
        if near is not None:
            return f"{s.suite}/{s.id} and {HELD_OUT}/{near}, {NEAR}"
    return ""


def _is_packaged(test: list[Scenario]) -> bool:
    """Whether `test` holds exactly the package's held-out scenes."""
    try:
        return packaged_file(HELD_OUT_DATA).hashes == {scene_hash(s) for s in test}
    except VgpaError:  # no packaged file: not these scenes
        return False


def _write_json(path: Path, doc: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(path)


@app.command("certify")
def certify_command(
    suite: Annotated[Path, typer.Argument(help="A folder of scenario .json files (or the top "
                                          "folder holding train/ and test/).")],
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trial starts per scene (the "
                                        "evaluation protocol's trial seeds 0..N-1).")] = 3,
) -> None:
    """Certify every scene of a suite with the privileged oracle and write the certificate
    into each scenario file (key `certificate`: per trial, solved or not, the plan that
    harvests and the rollouts the search took).

    Example: vgpa scenarios certify scenarios/test --trials 3
    """
    from vgpa_cli.evaluation.certify import Certifier, certificate_summary

    files = suite_files(suite)
    scenarios = [load_scenario(f) for f in files]
    for f in files:  # each file gets its certificate written into it
        check_out_file(f, "scenario file")
    certifier = Certifier(trials)
    done: list[Scenario] = []
    try:
        with _bar("certifying", len(files)) as advance:
            for f, s in zip(files, scenarios):
                c = dataclasses.replace(s, certificate=certifier(s))
                write_scenario_file(c, f)
                done.append(c)
                advance(c)
    finally:
        certifier.close()
    _print_certificates(certificate_summary(done), f"{suite}: {len(done)} scenes certified "
                                                   f"({trials} trial starts each)")


def _print_certificates(summary: dict, title: str) -> None:
    table = Table(title=title)
    for col in ("level", "scenes", "trial starts solved", "mean rollouts"):
        table.add_column(col, justify="left" if col == "level" else "right")
    for lvl in LEVELS:
        if lvl in summary:
            r = summary[lvl]
            table.add_row(lvl, str(r["scenes"]), f"{r['solved']}/{r['trials']}",
                          "–" if r["rollouts"] != r["rollouts"] else f"{r['rollouts']:.1f}")
    console.print(table)


@app.command("list")
def list_(
    suite: Annotated[Path, typer.Argument(help="A folder of scenario .json files.")],
) -> None:
    """Print a table of a suite's scenarios: id, level, obstacle count, certificate.

    Example: vgpa scenarios list scenarios/test
    """
    scenarios = load_suite(suite)
    table = Table(title=f"{suite} — {len(scenarios)} scenarios")
    table.add_column("id")
    table.add_column("level")
    table.add_column("obstacles", justify="right")
    table.add_column("certified", justify="right")
    table.add_column("rollouts", justify="right")
    for s in scenarios:
        cert = s.certificate
        if cert:
            ts = cert["trials"]
            solved = f"{sum(t['solved'] for t in ts)}/{len(ts)}"
            rollouts = ",".join(str(t["rollouts"]) for t in ts)
        else:
            solved, rollouts = "no", "–"
        table.add_row(s.id, s.level, str(len(s.obstacles)), solved, rollouts)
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
    check_out_file(png, "--png")
    scenario = load_scenario(file)
    draw = perception_overlay(detector, weights) if overlay else None
    out = render_scenario_png(scenario, png, overlay=draw)
    console.print(f"wrote {out}")


def copy_suite(src: Path, dst: Path) -> None:  # used by tests and demos to make small suites
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.glob("*.json")):
        shutil.copy(f, dst / f.name)
