"""The push bench's scores (issue 20): `teachers.bench_trial` trials on a suite, per level.

A trial's options come from the vision-guided schedule, its pushes from the policy under
test, its grasp from the tuned scripted swallow replanned at every step — so its harvest
measures the push alone (`teachers.bench_trial`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

from vgpa_cli.teachers.bench_trial import PushPolicy, PushTrial, push_trial
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.scenarios.model import LEVELS, Scenario


def evaluate_push(env, scenarios: Sequence[Scenario], trials: int, push: PushPolicy | None,
                  per_trial: Callable[[Any, Scenario, int], PushPolicy] | None = None,
                  workers: int | None = None, **kw: Any) -> list[PushTrial]:
    """Every scene × trial (the protocol's trial seeds) with `push`, or with the push
    `per_trial(env, scene, seed)` gives for that trial (the privileged teacher's choice,
    made by its own rollouts of the trial's world before the trial); the trials in
    `workers` forked processes (`evaluation.parallel`: the same outcomes for any number)."""
    def one(job: tuple[Scenario, int]) -> PushTrial:
        s, k = job
        seed = trial_seed(s, k)
        policy = push if per_trial is None else per_trial(env, s, seed)
        return push_trial(env, s, seed, policy, **kw)

    return list(trial_map(one, [(s, k) for s in scenarios for k in range(trials)], workers))


def summarise(records: Sequence[PushTrial]) -> dict[str, dict[str, float]]:
    """Per level and `all`: pushes reaching their sub-goal (true, perceived), hand-overs in
    the initiation set, harvest — rates and counts."""
    out: dict[str, dict[str, float]] = {}
    for level in (*LEVELS, "all"):
        rs = [r for r in records if level == "all" or r.level == level]
        if not rs:
            continue
        pushes = sum(r.pushes for r in rs)
        handovers = sum(r.handover for r in rs)
        out[level] = {
            "trials": len(rs), "pushes": pushes,
            "reached_true": sum(r.reached_true for r in rs) / pushes if pushes else float("nan"),
            "reached_perceived": (sum(r.reached_perceived for r in rs) / pushes
                                  if pushes else float("nan")),
            "handovers": handovers,
            "handover_in_set": (sum(r.handover_in_set for r in rs) / handovers
                                if handovers else float("nan")),
            "harvest": sum(r.harvest for r in rs) / len(rs),
            "failures": dict(Counter(r.failure for r in rs if not r.harvest)),
            "failed_after_handover_in_set": sum(r.handover_in_set and not r.harvest
                                                for r in rs),
            "push_steps": sum(r.push_steps for r in rs),
        }
    return out


def store_push_evaluation(store, records: Sequence[PushTrial], scenarios: Sequence[Scenario],
                          trials: int, method: str, *, suite: str, perception: str,
                          world: dict[str, Any] | None, purpose: str | None) -> int:
    """`evaluate_push`'s trials (in its order: scene × trial) as one finished evaluation of
    the database — success is the harvest — so a bench arm is compared with its start trial
    by trial (`vgpa compare eval:A eval:B`) and a choice made on it is a record. `purpose`
    has no default: a bench evaluation says whether it chooses (`suites.is_choice`; a
    choosing one on held-out scenes is refused) or reports (None, or another purpose)."""
    from vgpa_cli.suites import refuse_choice_on_held_out, suite_hash, suite_split

    refuse_choice_on_held_out(scenarios, purpose)
    jobs = [(s, k) for s in scenarios for k in range(trials)]
    if len(jobs) != len(records):
        raise ValueError("records and scene × trial jobs differ in number")
    eid = store.create_evaluation(method, suite, perception, trials,
                                  suite_hash=suite_hash(list(scenarios)),
                                  suite_split=suite_split(list(scenarios)),
                                  world_config=world, purpose=purpose)
    for (s, k), r in zip(jobs, records):
        store.add_trial(eid, scenario_id=s.id, level=s.level, trial=k, success=int(r.harvest),
                        failure_reason=None if r.harvest else (r.failure or "timeout"),
                        harvest_time_s=r.sim_time_s, sim_time_s=r.sim_time_s,
                        compute_time_s=0.0, steps=r.steps)
    store.finish_evaluation(eid)
    return eid
