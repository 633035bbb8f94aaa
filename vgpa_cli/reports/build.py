"""Everything `vgpa report` writes from one results database into one folder.

    written = write_reports(Store(url, create=False), Path("reports"))

Table I (`table1.md/.csv/.tex`), the README's headline table (`headline.md`), the paired
comparisons of the shipped method (`paired.md`), the robustness table (when the database
holds shifted evaluations), a curve per run, and Fig. 2, Fig. 3,
the comparison tables and the paper's claims over the finished runs (`comparison.md`). The
same function writes the demo's own database into `reports/` and the committed record
(`results/vgpa-results.db`) into `reports/record/`, so the results page shows both the
same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from vgpa_cli.errors import VgpaError


@dataclass
class Written:
    """What `write_reports` wrote, and the frames it wrote it from."""

    out: Path
    trials: pd.DataFrame
    """Every trial of the database (the page's run pages read them all)."""
    epochs: pd.DataFrame
    table: pd.DataFrame
    """Table I (of `--suite`'s trials, if one was given)."""
    robustness: pd.DataFrame | None
    headline: str
    paths: list[Path] = field(default_factory=list)
    paired: list = field(default_factory=list)
    """The shipped method's paired comparisons (`reports.paired.Pairing`)."""


def write_reports(store, out: Path, suite_hash: str | None = None,
                  robustness_perception: str = "camera") -> Written:
    """Write the report files of `store` into `out` (module doc); `suite_hash`: only that
    suite's Table I. A database with no runs and no evaluations is a one-line error."""
    from vgpa_cli.reports.curves import write_run_curves
    from vgpa_cli.reports.figures import write_comparison
    from vgpa_cli.reports.headline import HEADLINE_FILE, headline
    from vgpa_cli.reports.paired import write_paired
    from vgpa_cli.reports.robustness import write_robustness
    from vgpa_cli.reports.table1 import select_suite, write_table1

    out = Path(out)
    every = store.trials_frame()
    runs = store.list_runs()
    if every.empty and not runs:
        raise VgpaError(f"the database '{store.url}' holds no runs and no evaluations: "
                        "nothing to report (run `vgpa eval --baseline direct` or `vgpa "
                        "train` first)")
    trials = every if suite_hash is None else select_suite(every, suite_hash)
    table, paths = write_table1(trials, out)
    text = headline(trials, {r.id: r.seed for r in runs})
    (out / HEADLINE_FILE).write_text(text, encoding="utf-8")
    paths.append(out / HEADLINE_FILE)
    paired, path = write_paired(trials, runs, out)
    paths.append(path)
    robust, rpaths = write_robustness(trials, out, suite_hash=suite_hash,
                                      perception=robustness_perception)
    paths += rpaths
    epochs = store.epochs_frame()
    paths += write_run_curves(epochs, out)
    # Fig. 2, Fig. 3, epochs to 90 % and final success over seeds: finished runs only (a
    # run still training would end its curve, and its seed, early)
    finished = [r.id for r in runs if r.status == "FINISHED"]
    paths += write_comparison(store.epochs_frame(finished), out, table)
    return Written(out, every, epochs, table, robust if rpaths else None, text, paths, paired)
