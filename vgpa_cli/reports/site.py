"""`vgpa report --html`: what `vgpa report` wrote, tied together as one static site.

`OUT/index.html` opens from the disk in any browser, with no server and no network: the
style and the script that sorts tables are inline, every picture and link is a relative file
under OUT. The pages are Jinja2 templates (`reports/templates/`); this module only gathers
what they show:

- `index.html`, in this order (issue 31: the headline first): Table I's unshifted rows per
  suite (the held-out one first; the rows and keys of `table1.csv`, which each row carries
  as `data-*` attributes; sortable), the shipped method's paired comparisons with
  `vgpa-dagger` and the scripted push (`paired.md`), the robustness pivot (method × shift,
  each shift with and without camera calibration) and figure when the database holds
  shifted evaluations, Table I's shifted rows (folded), the training comparison and the
  paper's claims (`comparison.md`), Fig. 2 and Fig. 3, every run, the episode GIFs of no
  run, the files;
- `pages/run-<id>.html` per training run: its record, config and world, its curve, last
  epochs, evaluations and the episode GIFs `vgpa render --run` wrote of it;
- `pages/suite-<content>.html` per suite of Table I: its rows, the generator's manifest, each
  scene's oracle certificate and the scene renders in `OUT/scenes/` (`vgpa scenarios show`).

    index = write_site(store, Path("reports"), trials, epochs, table, robustness=True)
"""

from __future__ import annotations

import json
import math
import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pandas as pd
from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape
from markupsafe import Markup

from vgpa_cli.version import __version__
from vgpa_cli.reports.curves import curve_path
from vgpa_cli.reports.figures import FIG2, FIG3
from vgpa_cli.reports.runs import percent, run_rows, world_summary
from vgpa_cli.reports.table1 import (
    UNHASHED, by_suite, detector_label, extra_columns, interval_text, method_label, parts,
    pct, seconds_text, suite_heading,
)
from vgpa_cli.scenarios.model import LEVELS

INDEX = "index.html"
RECORD = "record"
"""The folder (under OUT) of the committed record's report (`vgpa report --record`)."""
PAGES = "pages"
"""The folder (under OUT) of the run and suite pages."""
KEY_ATTRS = ["suite", "split", "suite_path", "method", "privileged", "perception", "detector",
             "weights", "shift", "world", "calibrate", "level", "trials", "successes"]
"""The columns of `table1.csv` every HTML row of Table I carries as `data-*` attributes."""
FIGURES = ((FIG2, "Fig. 2 — VGPA vs HAC: validation success, mean and 95 % CI over seeds"),
           (FIG3, "Fig. 3 — ablations of vision guidance (NO-VG) and PAES (NO-PAES)"))
EPISODE_OF_RUN = re.compile(r"^run(\d+)-")
"""`vgpa render --run N` names its GIFs `runN-…` (`cli/render.py`)."""


def write_site(store, out: str | Path, written, record=None, record_store=None) -> Path:
    """Write `out/index.html` and its pages from what `vgpa report` just wrote into `out`
    (`written`: `reports.build.Written` of `store`); with `record` (the `Written` of the
    committed record, `record_store`, in `out/RECORD/`) the index shows it first, labelled,
    and this database's after it as what was run here. Returns the index's path."""
    out = Path(out)
    pages = out / PAGES
    pages.mkdir(parents=True, exist_ok=True)
    for stale in [*pages.glob("run-*.html"), *pages.glob("suite-*.html")]:
        stale.unlink()  # a page of a run or suite no longer in the database
    env = _environment()
    common = {"version": __version__, "db": _shown_url(store.url),
              "generated": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M")}
    suites = [_suite(g) for g in by_suite(written.table)]
    page_of_hash = {s["hash"]: s["page"] for s in suites if s["hash"] != UNHASHED}
    runs = run_rows(store)
    gifs = sorted((out / "episodes").glob("*.gif")) if (out / "episodes").is_dir() else []
    for s in suites:
        _render(env, "suite.html", pages / s["page"], root="../", title=s["heading"],
                suite=s, **_suite_files(s, out), **common)
    per_eval = _evaluation_success(written.trials)
    for r in runs:
        _render(env, "run.html", pages / _run_page(r["id"]), root="../",
                title=f"run {r['id']}: {r['name']}",
                **_run(r, store, out, written.epochs, per_eval, page_of_hash, gifs), **common)
    index = out / INDEX
    _render(env, "index.html", index, root="", title="vgpa results",
            here=_results(written, pages=True),
            runs=[{**r, "page": f"{PAGES}/{_run_page(r['id'])}"} for r in runs],
            comparison=_markdown(out / "comparison.md"),
            figures=_figures(out),
            episodes=[g.name for g in gifs if not EPISODE_OF_RUN.match(g.name)],
            files=sorted(p.name for p in out.iterdir() if p.is_file() and p.name != INDEX),
            record=_record(record, record_store, out) if record is not None else None,
            **common)
    return index


def _figures(folder: Path, prefix: str = "") -> list[tuple[str, str]]:
    """Fig. 2 and Fig. 3 as written into `folder`, as (src relative to the index, caption)."""
    return [(prefix + f, caption) for f, caption in FIGURES if (folder / f).is_file()]


def _record(written, store, out: Path) -> dict[str, Any]:
    """What the index shows of the committed record (`RECORD`): its headline table, Table I,
    Fig. 2, Fig. 3, claims and runs, every file under `out/RECORD/`."""
    folder = Path(written.out)
    return {"db": _shown_url(store.url), "dir": RECORD,
            "headline": _markdown(folder / "headline.md", title=False),
            "results": _results(written, pages=False, prefix=f"{RECORD}/"),
            "figures": _figures(folder, f"{RECORD}/"),
            "comparison": _markdown(folder / "comparison.md"),
            "runs": run_rows(store),
            "files": sorted(p.name for p in folder.iterdir() if p.is_file())}


def _results(written, pages: bool, prefix: str = "") -> dict[str, Any]:
    """What the index shows of one report in its order (module doc): Table I's unshifted
    and shifted parts (`table1.parts`; each linked to its suite's page with `pages`), the
    paired comparisons, the robustness pivot and figure; `prefix`: where its files are,
    relative to the index."""
    from vgpa_cli.reports.paired import NOTE as PAIRED_NOTE
    from vgpa_cli.reports.robustness import pivot

    plain, shifted = [], []
    for title, g in parts(written.table):
        part = {**_suite(g), "heading": title}
        part["page"] = f"{PAGES}/{part['page']}" if pages else None
        (shifted if (g["shift"] != "").any() else plain).append(part)
    p = pivot(written.robustness) if written.robustness is not None else None
    return {"plain": plain, "shifted": shifted, "prefix": prefix,
            "paired": _pairings(written.paired), "paired_note": PAIRED_NOTE,
            "pivot": _pivot(p) if p is not None else None,
            "robustness_png": prefix + "robustness.png" if p is not None else None}


def _pairings(pairings) -> list[dict[str, Any]]:
    """The paired comparisons a suite at a time, each as its table's cells or its line."""
    from vgpa_cli.evaluation.compare import verdict_line
    from vgpa_cli.reports.paired import HEAD, rows, sides, title

    groups: list[dict[str, Any]] = []
    for p in pairings:
        if not groups or groups[-1]["suite"] != p.suite:
            groups.append({"suite": p.suite, "items": []})
        item = {"title": title(p), "against": p.against, "note": p.note}
        if p.comparison is not None:
            item |= {"sides": sides(p), "head": HEAD, "rows": rows(p.comparison),
                     "verdict": verdict_line(p.comparison),
                     "decided": p.comparison.overall.verdict != "no difference"}
        groups[-1]["items"].append(item)
    return groups


def _pivot(p) -> dict[str, Any]:
    """The robustness pivot's header rows and cells (`robustness.pivot`)."""
    from vgpa_cli.reports.robustness import (
        PIVOT_NOTE, calibration_label, cell_text, shift_label,
    )

    return {"heading": p.heading, "note": PIVOT_NOTE, "span": len(p.calibrations),
            "shifts": [shift_label(s) for s in p.shifts],
            "calibrations": [calibration_label(c) for _, c in p.columns],
            "rows": [{"label": label, "privileged": privileged,
                      "cells": [cell_text(cells.get((s, c)), s) for s, c in p.columns]}
                     for label, privileged, cells in p.rows],
            "unshifted_only": list(p.unshifted_only)}


# ---------------------------------------------------------------------------- Jinja2
def _environment() -> Environment:
    env = Environment(loader=PackageLoader("vgpa_cli.reports", "templates"),
                      autoescape=select_autoescape(["html"]), undefined=StrictUndefined,
                      trim_blocks=True, lstrip_blocks=True)
    env.filters.update(pct=percent, seconds=lambda x: seconds_text(_nan(x)),
                       when=lambda t: t.replace("T", " ")[:19] if t else "–",
                       json_pretty=lambda d: json.dumps(d, indent=2, sort_keys=True,
                                                        default=str))
    env.globals["table1_head"] = TABLE1_HEAD
    return env


def _render(env: Environment, template: str, path: Path, **context: Any) -> None:
    path.write_text(env.get_template(template).render(**context), encoding="utf-8")


def _markdown(path: Path, title: bool = True) -> Markup | None:
    """A report's Markdown (its `# ` title left out: the page gives its own) as HTML; raw
    HTML in it is escaped. `title=False`: the file has no title to leave out."""
    if not path.is_file():
        return None
    from markdown_it import MarkdownIt

    text = path.read_text(encoding="utf-8")
    if title and text.startswith("# "):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    return Markup(MarkdownIt("commonmark", {"html": False}).enable("table").render(text))


def _shown_url(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


def _nan(x) -> float:
    return float("nan") if x is None else float(x)


# ---------------------------------------------------------------------------- Table I
def _suite(g: pd.DataFrame) -> dict[str, Any]:
    """One suite's Table I: heading, page, the shown key columns and its rows."""
    first = g.iloc[0]
    digest = str(first["suite"])
    slug = digest if digest != UNHASHED else "unhashed-" + re.sub(
        r"[^A-Za-z0-9_.-]+", "-", str(first["suite_path"])).strip("-")
    extra = extra_columns(g)
    return {"heading": suite_heading(g), "hash": digest, "page": f"suite-{slug}.html",
            "path": str(first["suite_path"] or ""), "split": str(first["split"] or ""),
            "extra": extra, "rows": [_table1_row(r, extra) for r in g.to_dict("records")]}


def _table1_row(r: dict[str, Any], extra: list[str]) -> dict[str, Any]:
    """A row of Table I: its `table1.csv` key as attributes (as the CSV writes them: NaN as
    empty), and its cells as shown, numbers with their sort value."""
    attrs = {c: "" if _missing(r[c]) else str(r[c]) for c in KEY_ATTRS}
    row = pd.Series(r)
    cells = [(method_label(row), None), (r["perception"], None), (detector_label(row), None)]
    cells += [(r[c] or "–", None) for c in extra]
    cells += [(r["level"], LEVELS.index(r["level"]) if r["level"] in LEVELS else len(LEVELS)),
              (str(r["runs"] or "–"), r["runs"]), (str(r["trials"]), r["trials"]),
              (str(r["successes"]), r["successes"]),
              (pct(r["success_rate"]), r["success_rate"]),
              (interval_text(r["ci_low"], r["ci_high"]), r["ci_low"]),
              (interval_text(r["seed_ci_low"], r["seed_ci_high"]), r["seed_ci_low"]),
              (seconds_text(r["mean_harvest_time_s"]), r["mean_harvest_time_s"]),
              (seconds_text(r["mean_search_time_s"]), r["mean_search_time_s"])]
    return {"attrs": attrs, "privileged": bool(r["privileged"]),
            "cells": [(text, None if _missing(v) else v) for text, v in cells]}


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


TABLE1_HEAD = ["level", "runs", "trials", "successes", "success %", "95 % CI (trials)",
               "95 % CI (seeds)", "mean harvest time (s)", "mean search time (s)"]
"""Table I's headers after method, perception, detector and the suite's extra columns."""


# ---------------------------------------------------------------------------- suite pages
def _suite_files(s: dict[str, Any], out: Path) -> dict[str, Any]:
    """What the suite's folder says of it now: the generator's manifest, each scene's
    certificate, the scene renders in `out/scenes/`. The folder may hold other content
    than the evaluated suite (regenerated since): then it says so and shows none of it."""
    from vgpa_cli.errors import VgpaError
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import short, suite_hash

    folder = Path(s["path"]) if s["path"] else None
    found: dict[str, Any] = {"manifest": None, "scenes": [], "note": None}
    if folder is None or not folder.is_dir():
        found["note"] = f"the folder {folder} is not here, so its scenes are not shown"
        return found
    try:
        scenarios = load_suite(folder)
    except VgpaError as e:
        found["note"] = f"its scenes cannot be read: {e}"
        return found
    if s["hash"] != UNHASHED and short(suite_hash(scenarios)) != s["hash"]:
        found["note"] = (f"{folder} now holds other scenes (content "
                         f"{short(suite_hash(scenarios))}): it was regenerated since these "
                         "evaluations, so its scenes are not shown")
        return found
    for m in (folder / "manifest.json", folder.parent / "manifest.json"):
        if m.is_file():
            doc = json.loads(m.read_text(encoding="utf-8"))
            found["manifest"] = {"file": str(m), "levels": doc.get(folder.name)
                                 or doc.get(s["split"]) or {}}
            break
    for sc in scenarios:
        render = out / "scenes" / f"{sc.id}.png"
        trials = (sc.certificate or {}).get("trials", [])
        found["scenes"].append({
            "id": sc.id, "level": sc.level, "obstacles": len(sc.obstacles),
            "certified": f"{sum(bool(t.get('solved')) for t in trials)}/{len(trials)}"
            if trials else "no",
            "rollouts": ", ".join(str(t.get("rollouts", "?")) for t in trials) or "–",
            "plans": [_plan_text(t) for t in trials],
            "render": f"../scenes/{render.name}" if render.is_file() else None})
    return found


def _plan_text(trial: dict[str, Any]) -> str:
    plan = trial.get("plan")
    head = f"trial {trial.get('trial', '?')}: {'solved' if trial.get('solved') else 'unsolved'}"
    if not isinstance(plan, dict):
        return head
    return head + " — " + ", ".join(f"{k} {v}" for k, v in sorted(plan.items()))


# ---------------------------------------------------------------------------- run pages
def _run_page(run_id: int) -> str:
    return f"run-{int(run_id)}.html"


def _evaluation_success(trials: pd.DataFrame) -> dict[int, dict[str, tuple[float, int]]]:
    """Per evaluation, per level and `all`: (success rate, trials) of its trials."""
    if trials.empty:
        return {}
    out: dict[int, dict[str, tuple[float, int]]] = {}
    for (eid, level), g in trials.groupby(["evaluation_id", "level"]):
        out.setdefault(int(eid), {})[str(level)] = (float(g["success"].mean()), len(g))
    for eid, g in trials.groupby("evaluation_id"):
        out[int(eid)]["all"] = (float(g["success"].mean()), len(g))
    return out


def _run(r: dict[str, Any], store, out: Path, epochs: pd.DataFrame,
         per_eval: dict[int, dict[str, tuple[float, int]]],
         page_of_hash: dict[str, str], gifs: list[Path]) -> dict[str, Any]:
    """What a run's page shows."""
    from vgpa_cli.suites import short
    from vgpa_cli.training.methods import regime_label

    curve = curve_path(out, r["id"], r["name"])
    mine = epochs[epochs["run_id"] == r["id"]].tail(10) if not epochs.empty else epochs
    evaluations = []
    for e in store.list_evaluations(run_id=r["id"]):
        digest = short(e.suite_hash) or UNHASHED
        evaluations.append({
            "id": e.id, "suite": e.suite, "content": short(e.suite_hash) or "–",
            "suite_page": page_of_hash.get(digest), "split": e.suite_split or "–",
            "perception": e.perception, "detector": e.detector or "–",
            "shift": e.shift or "–", "trials": e.n_trials, "finished": e.finished,
            "created": e.created_at.strftime("%Y-%m-%d %H:%M") if e.created_at else "–",
            "levels": [per_eval.get(e.id, {}).get(lvl) for lvl in (*LEVELS, "all")]})
    return {"run": r, "label": regime_label(r["method"], r["config"]),
            "world_text": world_summary(r["world"]),
            "curve": f"../curves/{curve.name}" if curve.is_file() else None,
            "epochs": mine.to_dict("records"), "evaluations": evaluations,
            "levels": [*LEVELS, "all"],
            "gifs": [f"../episodes/{g.name}" for g in gifs
                     if (m := EPISODE_OF_RUN.match(g.name)) and int(m.group(1)) == r["id"]]}
