"""`vgpa ship`: choose the seed of a method that ships, by the rule, and ship it.

Examples:
    vgpa ship --method vgpa-ibrl --dry-run               # the choice on val, nothing written
    vgpa ship --method vgpa-ibrl --out vgpa_cli/data/pretrained --force
    vgpa ship --method vgpa-dagger --runs 12,13,14,15,16 --dry-run   # these seeds only
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vgpa_cli.cli._common import DbOption, WorkersOption, console, fail, is_tty
from vgpa_cli.paths import check_in_dir, check_out_dir


def parse_ids(text: str, flag: str) -> list[int]:
    """`12,13,14` → [12, 13, 14]; a bad list is a one-line error."""
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"{flag} takes comma-joined run ids, not {text!r}")


def ship_command(
    method: Annotated[str, typer.Option("--method", help="The trained method whose seeds "
                                        "compete (every FINISHED run of it in --db).")],
    suite: Annotated[Path, typer.Option("--suite", help="The validation split the choice is "
                                        "made on (a held-out scene is refused).")]
    = Path("scenarios/val"),
    test_suite: Annotated[Path, typer.Option("--test-suite", help="The held-out suite of the "
                                             "shipped policy's test row (read after the "
                                             "choice).")] = Path("scenarios/test"),
    out: Annotated[Path, typer.Option("--out", help="Where the shipped policy is written.")]
    = Path("vgpa_cli/data/pretrained"),
    force: Annotated[bool, typer.Option("--force", help="Replace a policy already in --out.")]
    = False,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Choose and print; evaluate what "
                                          "the choice needs, ship nothing.")] = False,
    competing: Annotated[str, typer.Option("--runs", help="The runs that compete, comma-joined "
                                      "ids (default: every FINISHED run of --method).")] = "",
    workers: WorkersOption = 0,
    db: DbOption = None,
) -> None:
    """Choose the run of --method that ships, by a rule stated before the runs, and ship it.

    The rule: the highest harvest over all levels on the validation split (by content;
    state perception, 3 trials per scene, unshifted), ties broken by dense, then by the lower
    seed (`vgpa_cli/export/choice.py`). Every run without its choosing evaluation on val is
    evaluated first, and that evaluation is stored with its purpose (`choose seed: METHOD`),
    so the choice is in the record and can be re-derived from it; a --suite holding a
    held-out scene (by content, whatever its label) is refused before anything runs. Only
    then is the held-out
    suite read: the chosen run's test row (its camera evaluation × 3) is evaluated if it has
    none, and the run is shipped as `vgpa export --run ID --ship` does — nothing of the test
    suite is printed beside the choice.

    Example: vgpa ship --method vgpa-ibrl --dry-run

    Example: vgpa ship --method vgpa-ibrl --out vgpa_cli/data/pretrained --force

    Example: vgpa ship --method vgpa-dagger --runs 12,13,14,15,16 --dry-run
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.protocol import evaluate, evaluate_missing
    from vgpa_cli.export.choice import RULE, candidates, choose_seed, purpose
    from vgpa_cli.export.ship import ship_run
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import refuse_held_out, suite_hash
    from vgpa_cli.training.methods import TRAINED, controller_for_run, method as lookup
    from vgpa_cli.training.runner import run_world

    lookup(method, TRAINED)
    check_in_dir(suite, "--suite")
    if not dry_run:
        check_in_dir(test_suite, "--test-suite")
        check_out_dir(out, "--out")
    scenes = load_suite(suite)
    refuse_held_out(scenes, f"choosing the seed that ships ({purpose(method)})")
    store = Store(db)
    digest = suite_hash(scenes)
    runs = [r for r in store.list_runs() if r.method == method and r.status == "FINISHED"]
    if runs_only := parse_ids(competing, "--runs"):
        unknown = sorted(set(runs_only) - {r.id for r in runs})
        if unknown:
            fail(f"--runs: {', '.join(map(str, unknown))} is no FINISHED run of {method}")
        runs = [r for r in runs if r.id in runs_only]
    if not runs:
        fail(f"no FINISHED run of {method} in the database")
    ids = [r.id for r in runs]
    have = {c.run_id for c in candidates(store, method, digest, ids)}
    for r in runs:
        if r.id in have:
            continue
        from vgpa_cli.evaluation.perception import make_env

        env = make_env(scenes, "state", None, world=run_world(r))
        try:
            evaluate(controller_for_run(r), scenes, 3, "state", store, r.method, run_id=r.id,
                     suite=str(suite), progress=is_tty(), env=env, workers=workers,
                     purpose=purpose(method))
        finally:
            env.close()
    table = Table(title=f"{method} on {suite} (val): {RULE}")
    for col in ("run", "seed", "harvest %", "dense %", "trials", "evaluation"):
        table.add_column(col, justify="right")
    chosen = choose_seed(store, method, digest, ids)
    field = candidates(store, method, digest, ids)
    for c in field:
        mark = " ←" if c.run_id == chosen.run_id else ""
        table.add_row(str(c.run_id), str(c.seed), f"{100 * c.harvest:.1f}",
                      f"{100 * c.dense:.1f}", str(c.trials), f"{c.evaluation_id}{mark}")
    console.print(table)
    console.print(f"chosen: run {chosen.run_id} (seed {chosen.seed})")
    if dry_run:
        return
    record = store.get_run(chosen.run_id)  # only now the held-out suite: the test row
    evaluate_missing(store, load_suite(test_suite), str(test_suite), 3, "camera",
                     run_ids=[record.id], detector="color", progress=is_tty(),
                     workers=workers)
    choice = {"rule": RULE, "purpose": purpose(method), "suite": str(suite),
              "suite_hash": digest, "chosen_evaluation": chosen.evaluation_id,
              "candidates": [{"run_id": c.run_id, "seed": c.seed,
                              "evaluation_id": c.evaluation_id, "harvest": c.harvest,
                              "dense": c.dense, "trials": c.trials} for c in field]}
    written = ship_run(record, out, store, force=force, choice=choice)
    console.print(f"shipped run {record.id} into {out} ({len(written)} files)")
