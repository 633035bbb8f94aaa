"""Making the package's shipped policy from a trained run (`vgpa export --run ID --ship`).

Writes the layout `methods.vgpa.pretrained` reads: what acting reads of the checkpoint only (the
two actors in SB3's zip format without critics, target nets or optimisers, and DIOL's two
option-value nets — no replay buffers, PAES snapshots or curriculum pool), the run's
resolved config (its suite path made relative) and world, and `meta.json`: where it came
from (run, seed, code version — a run trained from uncommitted code is refused: its commit
alone would not say what ran), what it measured (the last epochs' validation success and
every finished evaluation of the run), and its **test row** (`TEST_ROW`): the run's camera
evaluation on the held-out suite × 3, with every trial's outcome, so that `vgpa eval
--pretrained --suite scenarios/test --trials 3 --perception camera` can be checked against
it trial by trial (`row_summary` is the one aggregate of the stored trials).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vgpa_cli.methods.vgpa.loaders import load_greedy_diol
from vgpa_cli.methods.vgpa.pretrained import (
    CONFIG_FILE, DIOL_FILE, META_FILE, POLICY_FILES, WORLD_FILE, TrainedPolicy, load_pretrained,
)
from vgpa_cli.rl.sb3_adapter import save_actor_only
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.export.bundle import policy_of_run

LAST_EPOCHS = 10
"""Validation success in meta.json is the mean of the run's last this-many epochs."""
TEST_ROW = {"suite_split": "test", "perception": "camera", "trials_per_scene": 3, "shift": ""}
"""What the shipped policy's test row is: Table I's reported row, the held-out suite × 3
trials through the camera, unshifted, in the run's own world."""
OUTCOME_FIELDS = ("scenario_id", "level", "trial", "success", "failure_reason", "steps")
"""What meta.json keeps of each trial of the test row (what a re-run must reproduce)."""


def run_figures(store: Store, run_id: int) -> dict[str, Any]:
    """What a run measured, for meta.json: validation success over its last epochs, and the
    success rate of each finished evaluation (with what its Table I row is keyed by)."""
    epochs = store.epochs_frame([run_id])
    tail = epochs.tail(LAST_EPOCHS)
    source = "training scenes"  # before the val split (issue 25) validation ran on these
    if len(tail) and isinstance(tail["extra"].iloc[-1], str):
        source = json.loads(tail["extra"].iloc[-1]).get("val_source") or source
    figures: dict[str, Any] = {
        "validation": {"epochs": int(len(tail)),
                       "last_epoch": int(tail["epoch"].max()) if len(tail) else 0,
                       "high_success": float(tail["high_success"].mean()) if len(tail) else None,
                       "low_success": float(tail["low_success"].mean()) if len(tail) else None,
                       "text": f"mean greedy validation success of the last {LAST_EPOCHS} "
                               f"epochs ({source})"},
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


def row_summary(outcomes: list[dict[str, Any]]) -> dict[str, Any]:
    """The row of a list of trial outcomes: trials, successes, success, success by level."""
    levels: dict[str, list[int]] = {}
    for o in outcomes:
        levels.setdefault(str(o["level"]), []).append(int(o["success"]))
    wins = sum(int(o["success"]) for o in outcomes)
    return {"trials": len(outcomes), "successes": wins,
            "success": wins / len(outcomes) if outcomes else None,
            "success_by_level": {lvl: sum(v) / len(v) for lvl, v in sorted(levels.items())}}


def row_record(store: Store, evaluation: Any) -> dict[str, Any]:
    """meta.json's `test_row` of a finished evaluation: what it was (method, when — the
    evaluation's creation time, which `vgpa results add` keeps, where an id would not —,
    suite, content, perception, detector, trials per scene, shift), the command that
    reproduces it for the shipped policy, its summary and every trial's outcome."""
    t = store.trials_frame([evaluation.id]).sort_values(["scenario_id", "trial"])
    outcomes = [{k: (None if k == "failure_reason" and not isinstance(r[k], str) else
                     int(r[k]) if k in ("trial", "success", "steps") else r[k])
                 for k in OUTCOME_FIELDS} for r in t.to_dict("records")]
    detector = f" --detector {evaluation.detector}" if evaluation.detector else ""
    made = evaluation.created_at
    return {"method": evaluation.method,
            "evaluated_at": made.replace(tzinfo=None).isoformat() if made else None,
            "suite": portable_path(evaluation.suite), "suite_hash": evaluation.suite_hash,
            "suite_split": evaluation.suite_split, "perception": evaluation.perception,
            "detector": evaluation.detector, "shift": evaluation.shift,
            "trials_per_scene": evaluation.trials_per_scene,
            "command": (f"vgpa eval --pretrained --suite {portable_path(evaluation.suite)} "
                        f"--trials {evaluation.trials_per_scene} --perception "
                        f"{evaluation.perception}{detector}"),
            **row_summary(outcomes), "outcomes": outcomes}


def find_test_row(store: Store, record: Any) -> Any:
    """The run's latest finished evaluation that is its `TEST_ROW`; a one-line error naming
    the command that makes it when there is none."""
    from vgpa_cli.config import WorldConfig

    own = WorldConfig.from_dict(record.world_config)
    found = [e for e in store.list_evaluations(record.id) if e.finished
             and all(getattr(e, k) == v for k, v in TEST_ROW.items())
             and WorldConfig.from_dict(e.world_config) == own]
    if not found:
        raise VgpaError(f"run {record.id} has no finished evaluation to ship as its test row "
                        f"(camera, the held-out suite × 3, its own world): `vgpa eval --run "
                        f"{record.id} --suite scenarios/test --trials 3 --perception camera` "
                        "first")
    return found[-1]


def check_committed(record: Any) -> None:
    """A shipped policy is trained from a committed tree: refuse a run whose code version
    has no commit or says `.dirty`."""
    version = str(record.code_version or "")
    if "+g" not in version or version.endswith(".dirty"):
        raise VgpaError(f"run {record.id} was trained from "
                        f"{'uncommitted code' if version.endswith('.dirty') else 'no git checkout'}"
                        f" (code version {version or '?'}): ship only a run trained from a "
                        "committed tree, whose commit says what ran")


def ship_policy(policy: TrainedPolicy, dest: Path, figures: dict[str, Any] | None = None,
                force: bool = False, row: dict[str, Any] | None = None,
                choice: dict[str, Any] | None = None) -> list[Path]:
    """Write `policy` in the shipped layout into `dest` (`row`: its test row, `row_record`);
    returns the files written. A folder that already holds a shipped policy is replaced only
    with `force`."""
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
    meta = {**policy.meta, "method": policy.method, "figures": figures or {},
            **({"test_row": row} if row is not None else {}),
            **({"choice": choice} if choice is not None else {})}
    settings = policy.settings
    config = settings.replace(run={"scenarios": portable_path(settings.run.scenarios)}).to_dict()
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


def ship_run(record: Any, dest: Path, store: Store, force: bool = False,
             choice: dict[str, Any] | None = None) -> list[Path]:
    """Ship run `record`'s policy into `dest`: trained from a committed tree, with its
    figures and its test row from `store`, and (`vgpa ship`) the choice that picked it: the
    rule, and every competing run's choosing evaluation."""
    check_committed(record)
    policy = policy_of_run(record)
    row = row_record(store, find_test_row(store, record))
    return ship_policy(policy, dest, run_figures(store, record.id), force, row, choice)
