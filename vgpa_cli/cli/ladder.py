"""`vgpa scenarios ladder`: write the learnability ladder's scenes (issue 32).

Examples:
    vgpa scenarios ladder --out scenarios/ladder --seed 0 --package-held-out
    vgpa scenarios ladder --out /tmp/ladder --seed 3 --no-certify
    vgpa eval --baseline direct --suite scenarios/ladder/stand/val --trials 3
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vgpa_cli.cli._common import console
from vgpa_cli.cli.scenarios import _bar, _is_packaged, _shared_content, _write_json
from vgpa_cli.errors import VgpaError
from vgpa_cli.paths import check_in_dir, check_out_dir, check_out_file
from vgpa_cli.scenarios.io import write_scenario
from vgpa_cli.scenarios.ladder import PAIRED, RUNGS, SPLITS, LadderConfig, generate_paired
from vgpa_cli.scenarios.ladder import level_rung
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.suites import (
    HELD_OUT, LADDER_HELD_OUT_DATA, MANIFEST, content_manifest, held_out_data_path,
    held_out_document,
)


def ladder_command(
    out: Annotated[Path, typer.Option("--out", help="Folder to write one folder per rung "
                                      "into, each holding train/, val/ and test/.")]
    = Path("scenarios/ladder"),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Ladder seed: same seed, same "
                                      "bytes.")] = 0,
    suites: Annotated[Path, typer.Option(
        "--suites", help="The suites whose levels are the rungs slight, moderate and dense "
        "(a folder holding train/, val/ and test/, as `vgpa scenarios gen` writes it).")]
    = Path("scenarios"),
    certify: Annotated[bool, typer.Option(
        "--certify/--no-certify", help="Keep only draws the oracle solves at every trial "
        "start, on both paired rungs (default); --no-certify skips the oracle (fast, for "
        "trying settings; the files carry no certificate).")] = True,
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trial starts certified per "
                                        "scene (the evaluation protocol's trial seeds).")] = 3,
    package_held_out: Annotated[bool, typer.Option(
        "--package-held-out", help="Also make the stand and peduncle rungs' test splits the "
        "package's held-out ladder scenes (vgpa_cli/data/held_out_ladder.json), refused "
        "from any folder: for the committed ladder only (--out scenarios/ladder --seed 0).")]
    = False,
) -> None:
    """Write the ladder's rungs, easiest first: `stand` (one unripe fruit beneath the target
    on a stand: pushed aside, it stays), `peduncle` (the same scenes, the fruit on its
    compliant peduncle: it swings back), then `slight`, `moderate` and `dense`.

    The stand and peduncle rungs are drawn together (scene k of a split is one draw in both,
    only the obstacle's mount differs): 60 train, 30 val and 30 test scenes each, every
    draw certified by the oracle on both rungs at every trial start or redrawn. The top
    three rungs are the --suites folder's levels as they are (its train, val and test
    scenes of that level). Each rung's manifest.json records the draws and the oracle's
    rejections and each split's scene hashes; OUT/manifest.json sums the ladder up.

    The package's held-out ladder scenes are replaced only with --package-held-out: a
    ladder drawn to try settings must not unguard the committed ladder's test scenes.

    Example: vgpa scenarios ladder --out scenarios/ladder --seed 0 --package-held-out
    """
    from vgpa_cli.evaluation.certify import Certifier

    cfg = LadderConfig()
    check_in_dir(suites, "--suites")
    for split in SPLITS:
        check_in_dir(suites / split, "--suites")
    folders = [out, *(out / r for r in RUNGS), *(out / r / s for r in RUNGS for s in SPLITS)]
    for folder in folders:  # before minutes of work
        check_out_dir(folder)
    for name in (out / MANIFEST, *(out / r / MANIFEST for r in RUNGS)):
        check_out_file(name)
    ladder_file = held_out_data_path(LADDER_HELD_OUT_DATA)
    if package_held_out:
        check_out_file(ladder_file, "--package-held-out")
    levels = {r: level_rung(suites, r) for r in RUNGS if r not in PAIRED}
    certifier = Certifier(trials) if certify else None
    tallies: dict = {}
    try:
        n = 2 * sum(cfg.counts().values())
        with _bar("generating", n) as advance:
            paired = generate_paired(seed, cfg, certify=certifier, manifest=tallies,
                                     on_scene=advance)
    finally:
        if certifier is not None:
            certifier.close()
    rungs = {**paired, **levels}
    overlap = _shared_content({split: [s for r in RUNGS for s in rungs[r][split]]
                               for split in SPLITS})
    if overlap:
        raise VgpaError(f"the ladder's splits share a scene's content ({overlap}): they must "
                        "be disjoint")
    suite_manifest = _read_manifest(suites / MANIFEST)
    for r in RUNGS:
        counts = tallies.get(r) or {s: {r: suite_manifest.get(s, {}).get(r)} for s in SPLITS
                                    if suite_manifest.get(s, {}).get(r)}
        _write_rung(out / r, rungs[r], counts if certify or r not in PAIRED else {})
    _write_json(out / MANIFEST, _summary(seed, suites, rungs, tallies, certify, trials))
    if package_held_out:
        tests = [s for r in PAIRED for s in rungs[r][HELD_OUT]]
        _write_json(ladder_file, held_out_document(tests, LADDER_HELD_OUT_DATA))
        console.print(f"the package's held-out ladder scenes are now those of "
                      f"{', '.join(str(out / r / HELD_OUT) for r in PAIRED)} ({ladder_file})")
    if not _is_packaged([s for r in levels for s in levels[r][HELD_OUT]]):
        console.print(f"note: {suites / HELD_OUT} is not the package's held-out split: the "
                      f"rungs {', '.join(levels)} read its test scenes, which training refuses "
                      f"only where {suites}/{MANIFEST} is known")
    _print_table(out, seed, rungs, tallies, certify)


def _write_rung(folder: Path, splits: dict[str, list[Scenario]], counts: dict) -> None:
    """One rung's train/, val/ and test/ (stale files of an older generation removed) and its
    manifest, in the suites' layout (so the guard reads it beside a split folder)."""
    for split, scenes in splits.items():
        d = folder / split
        if d.is_dir():
            for old in d.glob("*.json"):
                old.unlink()
        for s in scenes:
            write_scenario(s, d)
    _write_json(folder / MANIFEST, {**counts, "content": content_manifest(splits)})


def _read_manifest(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    except (OSError, json.JSONDecodeError) as e:
        raise VgpaError(f"{path}: the suite manifest cannot be read ({e})") from None


def _summary(seed: int, suites: Path, rungs: dict, tallies: dict, certify: bool,
             trials: int) -> dict:
    """OUT/manifest.json: what each rung is, its sizes and (certified) rejections, and every
    split's scene hashes across the rungs."""
    about = {r: ("generated: the target and one unripe fruit beneath it, on a "
                 f"{'stand' if r == 'stand' else 'compliant peduncle'}; paired with the "
                 f"{'peduncle' if r == 'stand' else 'stand'} rung (scene k is one draw in "
                 "both)") if r in PAIRED else
             f"the {r} scenes of {suites.as_posix()}/{{train,val,test}}" for r in rungs}
    return {
        "seed": seed, "rungs": list(rungs), "about": about,
        "certified": {"trials": trials} if certify else None,
        "sizes": {r: {s: len(v) for s, v in rungs[r].items()} for r in rungs},
        "draws": ({r: {s: t["slight"] for s, t in tallies[r].items()} for r in PAIRED}
                  if certify else {}),
        "content": {split: {sid: h for r in rungs
                            for sid, h in content_manifest({split: rungs[r][split]})[split]
                            .items()}
                    for split in SPLITS},
    }


def _print_table(out: Path, seed: int, rungs: dict, tallies: dict, certify: bool) -> None:
    table = Table(title=f"the ladder written to {out}/ (seed {seed}"
                        f"{', certified' if certify else ', not certified'})")
    table.add_column("rung")
    for split in SPLITS:
        table.add_column(split, justify="right")
    for r in rungs:
        cells = []
        for split in SPLITS:
            cell = str(len(rungs[r][split]))
            t = tallies.get(r, {}).get(split, {}).get("slight")
            if certify and t:
                cell += f" ({t['rejected']} of {t['drawn']} draws rejected)"
            cells.append(cell)
        table.add_row(r, *cells)
    console.print(table)
