"""Tuning the `scripted-push` baseline's rule on the training suite — never on the test suite.

A rule-based baseline deserves its best rule, but chosen the way a learnt method's
hyper-parameters are: by measured success on training scenes. `tune_push_plan` runs every plan
of a grid on every training scene × trial (the protocol's trial seeds) with the perception
given, and ranks the plans by success. A suite holding any scenario of the test split is
refused.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from vgpa_cli.teachers.scripted import PlanController, PushPlan
from vgpa_cli.evaluation.perception import make_env
from vgpa_cli.evaluation.protocol import run_trial
from vgpa_cli.scenarios.model import LEVELS, Scenario
from vgpa_cli.suites import refuse_held_out


@dataclass(frozen=True)
class PlanScore:
    plan: PushPlan
    success: float
    by_level: dict[str, float]
    trials: int


def push_grid(**axes: Iterable) -> list[PushPlan]:
    """Every combination of the given `PushPlan` fields (the others at their defaults)."""
    names = list(axes)
    return [PushPlan(**dict(zip(names, values)))
            for values in itertools.product(*(list(axes[n]) for n in names))]


def tune_push_plan(scenarios: Sequence[Scenario], plans: Sequence[PushPlan], trials: int = 3,
                   perception: str = "state",
                   on_plan: Callable[[PlanScore], None] | None = None) -> list[PlanScore]:
    """Every plan's success on `scenarios` × `trials`, best first (ties keep grid order)."""
    refuse_held_out(scenarios, "tuning the scripted push")
    env = make_env(scenarios, perception)
    scores: list[PlanScore] = []
    try:
        for plan in plans:
            wins: dict[str, list[int]] = {lvl: [] for lvl in LEVELS}
            for s in scenarios:
                for k in range(trials):
                    r = run_trial(env, PlanController(plan), s, k)
                    wins[s.level].append(r.success)
            flat = [w for v in wins.values() for w in v]
            score = PlanScore(plan, sum(flat) / len(flat),
                              {lvl: sum(v) / len(v) for lvl, v in wins.items() if v}, len(flat))
            scores.append(score)
            if on_plan is not None:
                on_plan(score)
    finally:
        env.close()
    order = sorted(range(len(scores)), key=lambda i: (-scores[i].success, i))
    return [scores[i] for i in order]
