"""`vgpa results`: the committed record (`results/vgpa-results.db`) and the README it writes.

Examples:
    vgpa results add --db sqlite:///runs/vgpa.db --run 3 --run 4 --evaluation 12
    vgpa results add --db sqlite:///runs/vgpa.db --evaluation 1 --evaluation 2
    vgpa results readme
    vgpa report --db sqlite:///results/vgpa-results.db --out reports/record
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vgpa_cli.cli._common import DbOption, console, fail

RECORD_URL = "sqlite:///results/vgpa-results.db"
"""The committed record: runs, epochs, evaluations and trials behind the README's figures."""
MAX_BYTES = 20 * 1024 * 1024
"""The record stays small enough to commit."""

app = typer.Typer(help="The committed record of results (results/vgpa-results.db) and the "
                  "README table it writes.", no_args_is_help=True, rich_markup_mode="markdown")

RecordOption = Annotated[str, typer.Option(
    "--to", help="The record to write into (SQLAlchemy URL).")]


@app.command("add")
def add(
    run: Annotated[list[int] | None, typer.Option(
        "--run", help="A finished run to copy, with its epochs and every finished evaluation "
        "of it (repeat for more).")] = None,
    evaluation: Annotated[list[int] | None, typer.Option(
        "--evaluation", help="A finished evaluation to copy, with its trials (and its run, "
        "if it has one; repeat for more).")] = None,
    db: DbOption = None,
    to: RecordOption = RECORD_URL,
) -> None:
    """Copy runs and evaluations from a working database (--db) into the record (--to).

    What is copied: each run's row and epochs, each evaluation's row and trials; not
    episodes, options or checkpoints, so the record stays small. A run already in the record
    (by name) and an evaluation already there (by what it is and when it was made) are kept
    as they are, so adding twice is adding once. Only finished runs and evaluations are
    copied.

    Then `vgpa results readme` rewrites the README's "Where it stands" from the record, and
    `vgpa report --db sqlite:///results/vgpa-results.db` writes every table.

    Example: vgpa results add --db sqlite:///runs/vgpa.db --run 3 --evaluation 12
    """
    from vgpa_cli.db.store import Store

    if not run and not evaluation:
        fail("give at least one --run RUN_ID or --evaluation EVALUATION_ID to copy")
    source = Store(db, create=False)
    record = Store(to)
    n = record.copy_from(source, run or (), evaluation or ())
    console.print(f"{to}: {n['runs']} run(s) and {n['evaluations']} evaluation(s) copied, "
                  f"{n['runs_kept']} run(s) and {n['evaluations_kept']} evaluation(s) were "
                  "there already", markup=False, highlight=False)
    _check_size(to)


@app.command("readme")
def readme(
    db: Annotated[str, typer.Option(
        "--db", help="The record to read (SQLAlchemy URL).")] = RECORD_URL,
    file: Annotated[Path, typer.Option(
        "--readme", help="The README to rewrite between its where-it-stands markers.")]
    = Path("README.md"),
) -> None:
    """Write the record's headline table into the README's "Where it stands".

    The table (Table I on the held-out suite, one line per method, state and camera side by
    side: what `vgpa report` writes as headline.md) replaces what lies between the README's
    two where-it-stands marker lines; nothing else in the file changes. The README's figures
    are regenerated, never edited by hand.

    Example: vgpa results readme
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.paths import check_in_file
    from vgpa_cli.reports.headline import headline, with_section

    check_in_file(file, "--readme")
    store = Store(db, create=False)
    body = headline(store.trials_frame(), {r.id: r.seed for r in store.list_runs()})
    if not body:
        fail(f"{db} holds no finished, unshifted evaluation on a held-out suite: nothing "
             "to write")
    text = file.read_text(encoding="utf-8")
    new = with_section(text, body, str(file))
    file.write_text(new, encoding="utf-8")
    console.print(f"{file}: where it stands rewritten from {db}"
                  + ("" if new != text else " (unchanged)"), markup=False, highlight=False)


def _check_size(url: str) -> None:
    from vgpa_cli.db.engine import checkpoint, parse_url

    checkpoint(url)
    u = parse_url(url)
    if u.get_backend_name() == "sqlite" and u.database:
        size = Path(u.database).stat().st_size
        if size > MAX_BYTES:
            console.print(f"warning: {u.database} is {size / 2**20:.1f} MB, above the "
                          f"{MAX_BYTES / 2**20:.0f} MB the repository keeps", markup=False,
                          highlight=False)
