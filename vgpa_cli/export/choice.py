"""Which seed ships: a rule stated before the runs, applied to the recorded val evaluations.

docs/design.md §6, "A choice is a record": the shipped seed of a method is the finished run whose
finished evaluation on the validation split (by content: the suite's hash; state
perception, unshifted, 3 trials per scene) harvests most over all levels; a tie goes to the
run that harvests more at dense; a tie there to the lower seed. Only evaluations made to
choose count (their `purpose` names the choice, `CHOOSE_SEED`), so a report on val cannot
decide it, and a test evaluation never can: the rule reads val alone. `choose_seed` is what
`vgpa ship` runs and what a test re-runs on the committed record.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from vgpa_cli.errors import VgpaError

CHOOSE_SEED = "choose seed: {method}"
"""The purpose an evaluation made for this choice carries (`vgpa ship` writes it)."""
RULE = ("the highest val harvest over all levels (state perception, 3 trials per scene, "
        "unshifted), ties broken by dense, then by the lower seed")


@dataclass(frozen=True)
class Candidate:
    run_id: int
    seed: int
    evaluation_id: int
    harvest: float
    dense: float
    trials: int

    @property
    def key(self) -> tuple:
        return (-self.harvest, -self.dense, self.seed)


def purpose(method: str) -> str:
    return CHOOSE_SEED.format(method=method)


def candidates(store, method: str, val_hash: str,
               run_ids: list[int] | None = None) -> list[Candidate]:
    """Every finished run of `method` (of `run_ids`, when given) with a finished choosing
    evaluation on the val content `val_hash`, scored by the rule (the latest such evaluation
    of a run counts)."""
    runs = {r.id: r for r in store.list_runs() if r.method == method and r.status == "FINISHED"
            and (run_ids is None or r.id in run_ids)}
    evs = [e for e in store.list_evaluations() if e.finished and e.run_id in runs
           and e.suite_hash == val_hash and e.perception == "state" and e.shift == ""
           and e.trials_per_scene == 3 and e.purpose == purpose(method)]
    latest: dict[int, Any] = {}
    for e in evs:
        latest[e.run_id] = e
    out = []
    for run_id, e in latest.items():
        t = store.trials_frame([e.id])
        dense = t[t["level"] == "dense"]["success"]
        out.append(Candidate(run_id, runs[run_id].seed, e.id, float(t["success"].mean()),
                             float(dense.mean()) if len(dense) else 0.0, len(t)))
    return sorted(out, key=lambda c: c.key)


def choose_seed(store, method: str, val_hash: str,
                run_ids: list[int] | None = None) -> Candidate:
    """The run the rule ships (module doc); one-line error when no run has its evaluation."""
    found = candidates(store, method, val_hash, run_ids)
    if not found:
        raise VgpaError(f"no finished {method} run has a choosing evaluation on val "
                        f"(content {val_hash[:12]}): `vgpa ship --method {method}` evaluates "
                        "each run there first")
    return found[0]
