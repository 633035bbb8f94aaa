"""The README's headline table, "Where it stands": Table I on the held-out suite in one line
per method, state and camera side by side, generated from a results database.

    text = headline(store.trials_frame(), seeds={run.id: run.seed for run in store.list_runs()})
    new_readme = with_section(readme_text, text)

One row per method × world × camera calibration on each held-out suite (by content),
unshifted; `state` is the ground-truth observer, `camera` the colour detector (other
detectors, shifts and suites are in Table I itself, `table1.md`). The cells are Table I's success rates (`table1.table1`:
the latest finished evaluation per key and run, a method's runs pooled); a method with
several runs gets a line of each run's `all` beneath it, by seed. A world is named after the
method only where it is not the method's own (`training.methods.resolve_settings`): a
`vgpa-dagger` row trained in its own `chain` world is plain `vgpa-dagger`, a `vgpa` row in
that world is `vgpa [push_goal=chain]`.

`vgpa report` writes it as `headline.md`; `vgpa results readme` puts it into README.md
between `BEGIN` and `END`, so the README's figures are regenerated, never hand-edited.
"""

from __future__ import annotations

import math
from functools import lru_cache

import pandas as pd

from vgpa_cli.errors import VgpaError
from vgpa_cli.reports.table1 import by_suite, method_label, pct, table1
from vgpa_cli.scenarios.model import LEVELS
from vgpa_cli.suites import HELD_OUT

BEGIN = ("<!-- where-it-stands: written by `vgpa results readme` from results/vgpa-results.db;"
         " do not edit by hand -->")
END = "<!-- /where-it-stands -->"
HEADLINE_FILE = "headline.md"
COLUMNS = ("state", "camera")
CAMERA_DETECTOR = "color"


@lru_cache(maxsize=None)
def own_world(method: str) -> str:
    """The world label (`table1.world_label`) a method trains in by its own settings:
    `default` for a baseline or a name the registry does not know."""
    from vgpa_cli.reports.table1 import world_label
    from vgpa_cli.training.methods import METHODS, TRAINED, resolve_settings

    base = method.split("[", 1)[0]
    if base not in METHODS or METHODS[base].kind != TRAINED:
        return "default"
    return world_label(resolve_settings(base, "default").world.to_dict())


def headline(trials: pd.DataFrame, seeds: dict[int, int] | None = None) -> str:
    """The headline table(s) in Markdown (module doc); `seeds`: run id → seed, for the
    per-run lines. An empty string when there is no held-out, unshifted evaluation."""
    t = table1(trials)
    if t.empty:
        return ""
    t = t[(t["split"] == HELD_OUT) & _shown(t)]
    parts = [_suite_table(g, trials, seeds or {}) for g in by_suite(t) if not g.empty]
    return "\n".join(parts)


def _shown(t: pd.DataFrame) -> pd.Series:
    """The evaluations the headline shows, of Table I's rows or of trials alike: unshifted,
    state perception or the camera through the colour detector with no weights."""
    return ((t["shift"].fillna("") == "") & (t["weights"].fillna("") == "")
            & ((t["perception"] == "state") | (t["detector"] == CAMERA_DETECTOR)))


def _suite_table(g: pd.DataFrame, trials: pd.DataFrame, seeds: dict[int, int]) -> str:
    first = g.iloc[0]
    per_run = _per_run(trials, first["suite"])
    rows = []
    for (method, world, calibrate), m in g.groupby(["method", "world", "calibrate"],
                                                   sort=False):
        label = method_label(m.iloc[0]) + ("" if world == own_world(method) else f" [{world}]")
        cells = {p: _levels(m[m["perception"] == p]) for p in COLUMNS}
        runs = int(m["runs"].max())
        key = (-1 if bool(m.iloc[0]["privileged"]) else 0,
               -_all(m, "state"), -_all(m, "camera"), label)
        lines = [f"| {label} | {runs or '–'} | {cells['state']} | {cells['camera']} |"]
        if runs >= 2:
            by_seed = {p: per_run.get((method, world, calibrate, p), {}) for p in COLUMNS}
            order = sorted({r for d in by_seed.values() for r in d},
                           key=lambda r: (seeds.get(r, r), r))
            names = " / ".join(str(seeds.get(r, f"run {r}")) for r in order)
            shown = {p: " / ".join(pct(by_seed[p][r]) if r in by_seed[p] else "–"
                                   for r in order) for p in COLUMNS}
            lines.append(f"| — seed {names} | | {shown['state']} | {shown['camera']} |")
        rows.append((key, lines))
    scenes = trials[trials["suite_hash"].fillna("").str.startswith(str(first["suite"]))
                    & (trials["suite_split"] == HELD_OUT)]
    per_scene = sorted(set(scenes["trials_per_scene"].dropna().astype(int)))
    n_scenes = scenes["scenario_id"].nunique()
    head = (f"Held-out suite `{first['suite_path']}` (content {first['suite']}): "
            f"{n_scenes} scenes × {'/'.join(map(str, per_scene))} trials per run, no shift; "
            "success %, slight / moderate / dense / **all**; state = ground-truth "
            "perception, camera = the colour detector; runs: the seeds pooled.")
    table = ["| method | runs | state: slight / moderate / dense / **all** | "
             "camera: slight / moderate / dense / **all** |", "|---|---:|---|---|"]
    for _, lines in sorted(rows, key=lambda r: r[0]):
        table += lines
    return head + "\n\n" + "\n".join(table) + "\n"


def _levels(m: pd.DataFrame) -> str:
    if m.empty:
        return "–"
    rate = dict(zip(m["level"], m["success_rate"]))
    cells = [pct(rate[lvl]) if lvl in rate else "–" for lvl in LEVELS]
    return " / ".join(cells) + f" / **{pct(rate['all'])}**"


def _all(m: pd.DataFrame, perception: str) -> float:
    x = m[(m["perception"] == perception) & (m["level"] == "all")]["success_rate"]
    return float(x.iloc[0]) if len(x) else -math.inf


def _per_run(trials: pd.DataFrame, suite: str) -> dict[tuple, dict[int, float]]:
    """(method, world, calibration, perception) → run id → its success over the suite,
    unshifted, the camera being the colour detector (the rows' own trials, Table I's)."""
    from vgpa_cli.reports.table1 import select_trials

    t = select_trials(trials)
    t = t[(t["suite"] == suite) & t["run_id"].notna() & _shown(t)]
    out: dict[tuple, dict[int, float]] = {}
    for (method, world, calibrate, perception, run), g in t.groupby(
            ["method", "world", "calibrate", "perception", "run_id"]):
        out.setdefault((method, world, calibrate, perception), {})[int(run)] = float(
            g["success"].mean())
    return out


def with_section(text: str, body: str, where: str = "README.md") -> str:
    """`text` with what lies between its `BEGIN` and `END` lines replaced by `body`; a
    one-line error when the markers are not there once each, in order."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise VgpaError(f"{where}: needs the lines {BEGIN!r} and {END!r} once each, in that "
                        "order, around the section to write")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{body.strip()}\n{END}{tail}"


def section(text: str) -> str:
    """What lies between the markers (stripped): the table as the README holds it."""
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
