"""A training run as people see it: its record, the validation success it stands at, and the
part of its world that is not the default world.

`vgpa runs list` (the table, `--json`) and the results page (`vgpa report --html`) both
read runs through `run_rows`, so the two never disagree on what a run's figures are.
"""

from __future__ import annotations

import dataclasses
import json
from datetime import datetime
from typing import Any


def run_rows(store) -> list[dict[str, Any]]:
    """One plain dict per run (oldest first): every field of its `RunRecord` (datetimes as
    ISO text, `world_config` as `world`) and its last epoch's validation success
    (`last_epoch`, `last_high_success` — the harvest —, `last_low_success`; None before its
    first epoch)."""
    last = store.last_epochs()
    rows = []
    for r in store.list_runs():
        row = {k: v.isoformat() if isinstance(v, datetime) else v
               for k, v in dataclasses.asdict(r).items()}
        row["world"] = row.pop("world_config")
        epoch, high, low = last.get(r.id, (None, None, None))
        rows.append({**row, "last_epoch": epoch, "last_high_success": high,
                     "last_low_success": low})
    return rows


def percent(x: float | None) -> str:
    """A success fraction as shown in tables: `57.2`, or `–` when there is none."""
    return "–" if x is None or x != x else f"{100 * x:.1f}"


def world_summary(world: dict | None) -> str:
    """The fields of a run's world that differ from the default world ('default' if none;
    a run stored before schema 2 trained in the default world)."""
    from vgpa_cli.config import WorldConfig, flatten

    if world is None:
        return "default (not recorded: a run from before schema 2)"
    base, mine = flatten(json.loads(json.dumps(WorldConfig().to_dict()))), flatten(world)
    changed = {k: v for k, v in mine.items() if base.get(k) != v}
    return ", ".join(f"{k} = {v!r}" for k, v in sorted(changed.items())) or "default"
