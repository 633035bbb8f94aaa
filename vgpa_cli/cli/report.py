"""`vgpa report`: Table I (md, csv, tex), the shipped method's paired comparisons, the
robustness table and the training curves the database holds.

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
    record: Annotated[str | None, typer.Option(
        "--record", help="With --html: also report this database (the committed record, "
        "sqlite:///results/vgpa-results.db) into OUT/record/ and show it on the page beside "
        "--db's, each labelled.")] = None,
    db: DbOption = None,
) -> None:
    """Write table1.md, table1.csv, table1.tex, headline.md, paired.md,
    robustness.md/.csv/.png and one training-curve PNG per run (and with --html the results
    page, OUT/index.html).

    A Table I row is one method × perception × suite × detector (and weights) × shift ×
    world × camera calibration (named after the method when not none: `scripted-push
    [calibrate cup]`), per level: success rate, its 95 % Wilson interval (and over seeds) and the mean
    harvest time of the successful trials, from the latest finished evaluation of each key
    and run. Suites are known by their content: a regenerated suite is a new suite, and rows
    of different suites, detectors or shifts are never pooled. The unshifted rows come
    first (on the held-out suite, the headline's), the shifted ones after them.

    headline.md is the README's "Where it stands" table: the held-out suite, unshifted, one
    line per method with state and camera side by side (`vgpa results readme` writes it into
    README.md).

    paired.md compares the shipped method (the run meta.json names, or its pretrained
    evaluation) trial by trial with vgpa-dagger and the scripted push on the held-out suite,
    unshifted: per level, both rates, A − B with its 95 % interval, the discordant trials,
    McNemar's p and the verdict; a counterpart with several seeds seed by seed, and a line
    saying so where the database has none.

    Fig. 2, Fig. 3 and the comparison tables count finished runs only; the paper's claims
    are checked on them and on Table I. The robustness table (written when the database
    holds shifted evaluations) gives, on one suite (--suite, else the held-out one) and one
    perception, each method's success under each domain shift and its drop from the method's
    own unshifted row, with seed intervals for trained methods; it opens with the pivot:
    a row per method, a column per shift, each with and without camera calibration.

    --html ties them together: index.html holds Table I's unshifted rows per suite
    (sortable), the paired comparisons, the robustness pivot and figure, Table I's shifted
    rows, the training comparison and the paper's claims, Fig. 2 and Fig. 3; a page per
    run (config, world, curve, evaluations, episode GIFs from reports/episodes/) and per
    suite (manifest, certificates, scene renders from reports/scenes/) hang from it. With
    --record the committed record's Table I, figures and claims come first, labelled, and
    --db's follow as what was run here.

    Example: vgpa report --suite scenarios/test --out reports/ --html
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.perception import PERCEPTIONS
    from vgpa_cli.reports.build import write_reports
    from vgpa_cli.reports.table1 import to_markdown

    if robustness_perception not in PERCEPTIONS:
        fail(f"unknown perception '{robustness_perception}' (state or camera)")
    if record is not None and not html:
        fail("--record shows the committed record on the results page: give --html too")
    check_out_dir(out)
    store = Store(db, create=False)
    kept = Store(record, create=False) if record is not None else None
    digest = None
    if suite is not None:
        from vgpa_cli.scenarios.io import load_suite
        from vgpa_cli.suites import suite_hash

        digest = suite_hash(load_suite(suite))
    written = write_reports(store, out, digest, robustness_perception)
    if suite is not None and written.table.empty:
        from vgpa_cli.suites import short

        console.print(f"no evaluations of the suite in {suite} (content {short(digest)}) "
                      "in the database", markup=False, highlight=False)
    if written.table.empty:
        console.print("no finished evaluations in the database yet "
                      "(run `vgpa eval --baseline direct` first)")
    else:
        typer.echo(to_markdown(written.table))
    if written.robustness is not None:
        from vgpa_cli.reports.robustness import to_markdown as robustness_markdown

        typer.echo(robustness_markdown(written.robustness))
    if written.paired:
        from vgpa_cli.reports.paired import to_markdown as paired_markdown

        typer.echo(paired_markdown(written.paired))
    for p in written.paths:
        console.print(f"wrote {p}", markup=False, highlight=False)
    if html:
        from vgpa_cli.reports.site import RECORD, write_site

        committed = (write_reports(kept, out / RECORD, digest, robustness_perception)
                     if kept is not None else None)
        index = write_site(store, out, written, record=committed, record_store=kept)
        console.print(f"results page: {index.resolve()}", markup=False, highlight=False,
                      soft_wrap=True)
