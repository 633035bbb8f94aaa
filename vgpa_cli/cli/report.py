"""`vgpa report`: Table I (md, csv, tex) and the training curves the database holds.

Examples:
    vgpa report
    vgpa report --suite scenarios/test --out reports/
    vgpa report --db sqlite:///runs/vgpa.db --out reports/
    vgpa report --suite scenarios/test --robustness-perception state
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vgpa_cli.cli._common import DbOption, console, fail
from vgpa_cli.paths import check_out_dir


def report_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for the tables and figures.")]
    = Path("reports"),
    suite: Annotated[Path | None, typer.Option(
        "--suite", help="Only this suite's Table I (the folder's scenarios, by content; "
        "default: every suite, each under its own heading, the held-out one first).")] = None,
    robustness_perception: Annotated[str, typer.Option(
        "--robustness-perception", help="Perception of the robustness table: camera (the "
        "sensor shifts act on rendered frames only) or state.")] = "camera",
    html: Annotated[bool, typer.Option(
        "--html", help="Also write OUT/index.html: every table, figure, run and suite on "
        "pages to open in a browser (static: no server, no network).")] = False,
    db: DbOption = None,
) -> None:
    """Write table1.md, table1.csv, table1.tex, robustness.md/.csv/.png and one
    training-curve PNG per run (and with --html the results page, OUT/index.html).

    A Table I row is one method × perception × suite × detector (and weights) × shift ×
    world × camera calibration (named after the method when not none: `scripted-push
    [calibrate cup]`), per level: success rate, its 95 % Wilson interval (and over seeds) and the mean
    harvest time of the successful trials, from the latest finished evaluation of each key
    and run. Suites are known by their content: a regenerated suite is a new suite, and rows
    of different suites, detectors or shifts are never pooled. Fig. 2, Fig. 3 and the
    comparison tables count finished runs only. The robustness table (written when the
    database holds shifted evaluations) gives, on one suite (--suite, else the held-out one)
    and one perception, each method's success under each domain shift and its drop from
    the method's own unshifted row, with seed intervals for trained methods.

    --html ties them together: index.html holds Table I per suite (sortable), the training
    comparison and the paper's claims, Fig. 2, Fig. 3 and the robustness table; a page per
    run (config, world, curve, evaluations, episode GIFs from reports/episodes/) and per suite
    (manifest, certificates, scene renders from reports/scenes/) hang from it.

    Example: vgpa report --suite scenarios/test --out reports/ --html
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.perception import PERCEPTIONS
    from vgpa_cli.reports.curves import write_run_curves
    from vgpa_cli.reports.robustness import write_robustness
    from vgpa_cli.reports.table1 import select_suite, to_markdown, write_table1

    if robustness_perception not in PERCEPTIONS:
        fail(f"unknown perception '{robustness_perception}' (state or camera)")
    check_out_dir(out)
    store = Store(db, create=False)
    trials = every_trial = store.trials_frame()
    if trials.empty and not store.list_runs():
        fail(f"the database '{store.url}' holds no runs and no evaluations: nothing to report "
             "(run `vgpa eval --baseline direct` or `vgpa train` first)")
    digest = None
    if suite is not None:
        from vgpa_cli.scenarios.io import load_suite
        from vgpa_cli.suites import short, suite_hash

        digest = suite_hash(load_suite(suite))
        trials = select_suite(trials, digest)
        if trials.empty:
            console.print(f"no evaluations of the suite in {suite} (content {short(digest)}) "
                          "in the database", markup=False, highlight=False)
    table, paths = write_table1(trials, out)
    robust, rpaths = write_robustness(trials, out, suite_hash=digest,
                                      perception=robustness_perception)
    paths += rpaths
    epochs = store.epochs_frame()
    curves = write_run_curves(epochs, out)
    # Fig. 2, Fig. 3, epochs to 90 % and final success over seeds (issue 6)
    from vgpa_cli.reports.figures import write_comparison
    # (finished runs only: a run still training would end its curve, and its seed, early)
    finished = [r.id for r in store.list_runs() if r.status == "FINISHED"]
    curves += write_comparison(store.epochs_frame(finished), out)
    if table.empty:
        console.print("no finished evaluations in the database yet "
                      "(run `vgpa eval --baseline direct` first)")
    else:
        typer.echo(to_markdown(table))
    if rpaths:
        from vgpa_cli.reports.robustness import to_markdown as robustness_markdown

        typer.echo(robustness_markdown(robust))
    for p in paths + curves:
        console.print(f"wrote {p}", markup=False, highlight=False)
    if html:
        from vgpa_cli.reports.site import write_site

        index = write_site(store, out, every_trial, epochs, table, bool(rpaths))
        console.print(f"results page: {index.resolve()}", markup=False, highlight=False,
                      soft_wrap=True)
