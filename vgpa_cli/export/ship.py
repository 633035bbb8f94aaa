"""Making the package's shipped policy from a trained run (`vgpa export --run ID --ship`).

Writes the layout `agents.pretrained` reads: what acting reads of the checkpoint only (the
two actors in SB3's zip format without critics, target nets or optimisers, and DIOL's two
option-value nets — no replay buffers, PAES snapshots or curriculum pool), the run's
resolved config (its suite path made relative) and world, and `meta.json` (where it came
from and what it measured: the last epochs' validation success and every finished
evaluation of the run).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vgpa_cli.agents.controller import load_greedy_diol
from vgpa_cli.agents.pretrained import (
    CONFIG_FILE, DIOL_FILE, META_FILE, POLICY_FILES, WORLD_FILE, TrainedPolicy, load_pretrained,
)
from vgpa_cli.agents.sb3_adapter import save_actor_only
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.export.bundle import policy_of_run

LAST_EPOCHS = 10
"""Validation success in meta.json is the mean of the run's last this-many epochs."""


def run_figures(store: Store, run_id: int) -> dict[str, Any]:
    """What a run measured, for meta.json: validation success over its last epochs, and the
    success rate of each finished evaluation (with what its Table I row is keyed by)."""
    epochs = store.epochs_frame([run_id])
    tail = epochs.tail(LAST_EPOCHS)
    figures: dict[str, Any] = {
        "validation": {"epochs": int(len(tail)),
                       "last_epoch": int(tail["epoch"].max()) if len(tail) else 0,
                       "high_success": float(tail["high_success"].mean()) if len(tail) else None,
                       "low_success": float(tail["low_success"].mean()) if len(tail) else None,
                       "text": f"mean greedy validation success of the last {LAST_EPOCHS} "
                               "epochs (training scenes)"},
        "evaluations": []}
    evaluations = [e for e in store.list_evaluations(run_id) if e.finished]
    trials = store.trials_frame([e.id for e in evaluations]) if evaluations else None
    for e in evaluations:
        t = trials[trials["evaluation_id"] == e.id] if trials is not None else []
        by_level = {str(lvl): float(g["success"].mean())
                    for lvl, g in t.groupby("level")} if len(t) else {}
        figures["evaluations"].append({
            "evaluation_id": e.id, "suite": e.suite, "suite_hash": e.suite_hash,
            "suite_split": e.suite_split, "perception": e.perception, "detector": e.detector,
            "shift": e.shift, "trials": int(len(t)),
            "success": float(t["success"].mean()) if len(t) else None,
            "success_by_level": by_level})
    return figures


def ship_policy(policy: TrainedPolicy, dest: Path, figures: dict[str, Any] | None = None,
                force: bool = False) -> list[Path]:
    """Write `policy` in the shipped layout into `dest`; returns the files written. A folder
    that already holds a shipped policy is replaced only with `force`."""
    dest = Path(dest)
    if (dest / META_FILE).exists() and not force:
        raise VgpaError(f"{dest} already holds a shipped policy ({dest / META_FILE}); "
                        "--force replaces it")
    missing = policy.missing()
    if missing:
        raise VgpaError(f"{policy.what} has no trained policy to ship (missing "
                        f"{policy.folder / missing[0]})")
    written = []
    for rel in POLICY_FILES:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if rel == DIOL_FILE:  # the two option-value nets, no targets or optimiser
            load_greedy_diol(policy.folder, policy.config).save_policy(target)
        else:  # the actor, no critics, targets or optimisers
            save_actor_only(policy.folder / rel, target)
        written.append(target)
    meta = {**policy.meta, "method": policy.method, "figures": figures or {}}
    config = {**policy.config, "scenarios": portable_path(policy.config.get("scenarios", ""))}
    for name, doc in ((CONFIG_FILE, config), (WORLD_FILE, policy.world.to_dict()),
                      (META_FILE, meta)):
        (dest / name).write_text(json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
        written.append(dest / name)
    load_pretrained(dest)  # it must read back as the layout says
    return written


def portable_path(path: str, root: Path | None = None) -> str:
    """A config's suite path as another machine can read it: relative to `root` (default
    the working directory, the project's root when `vgpa` runs there) when it lies below it,
    otherwise as it was. A shipped config must not carry the training machine's folders."""
    p = Path(path)
    if not path or not p.is_absolute():
        return path
    try:
        return str(p.relative_to((root or Path.cwd()).resolve()))
    except ValueError:
        return path


def ship_run(record: Any, dest: Path, store: Store | None = None, force: bool = False
             ) -> list[Path]:
    """Ship run `record`'s policy into `dest` (figures from `store`, if given)."""
    figures = run_figures(store, record.id) if store is not None else None
    return ship_policy(policy_of_run(record), dest, figures, force)
