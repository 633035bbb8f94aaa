"""The privileged teacher (docs/design.md §5 "Learning improves on its teacher"; Chen et al. 2019,
"learning by cheating"): at training time only, a plan search in the trial's own world
chooses the push, and an expert that can be asked at any state carries it out.

The reactive scripted push (`teachers.experts.PushExpert`) is one member of a family: its
direction (away from the target's axis, or across under it), its rim height and its
overshoot are the scripted push family's parameters (`teachers.scripted.PushPlan`, the
oracle's). The tuned push is a compromise over the training suite; on a given scene another
member can harvest where it does not. `PrivilegedTeacher.choose` rolls the members out in
the trial's world — the same env reset with the trial's seed, so the same world and the same
perception noise the learner will meet: the search is a copy of the trial — in the order of
`TEACHER_FAMILY`, each push followed by the reactive swallow, and keeps the first that
harvests (none: the first member). The search runs once per trial, not per step; the label
at any state the learner visits in that trial is the chosen member's action there.

What it knows that a robot does not: the outcome of a rollout in the true world. What it
hands the student: actions at perceived states only — the student (π_push's actor) reads
perception and the cup, as always. Its labels go through `LabelSet`, which refuses held-out
scenes. The teacher never acts in a learnt method's evaluation; its own harvest on the push
bench (`benchmarks/push_bench.py --arm teacher`), privileged like the oracle's, is the
reference row that bounds the student.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from vgpa_cli.teachers.bench_trial import push_trial
from vgpa_cli.teachers.experts import PushExpert
from vgpa_cli.teachers.scripted import TUNED_PUSH_PLAN, PushPlan
from vgpa_cli.config import WorldConfig
from vgpa_cli.scenarios.model import Scenario

TEACHERS = ("scripted", "privileged")


def _member(direction: str, rim: float, overshoot: float) -> PushPlan:
    return dataclasses.replace(TUNED_PUSH_PLAN, direction=direction, rim=rim,
                               overshoot=overshoot)


TEACHER_FAMILY: tuple[PushPlan, ...] = (
    _member("away", 0.5, 0.012),
    _member("away", 0.0, 0.012),  # the tuned push
    _member("away", 0.0, 0.002),
    _member("away", 0.5, 0.002),
    _member("across", 0.5, 0.002),
    _member("across", 0.0, 0.002),
    _member("across", 0.5, 0.012),
    _member("across", 0.0, 0.012),
)
"""The members the teacher tries, most often harvesting alone on the training suite first
(`scenarios/train` × 3 trials, state perception, each member with the reactive swallow:
296, 291, 290, 285, 284, 282, 258, 245 of 303; at dense 95, 90, 89, 84, 87, 88, 79, 70 of 99;
docs/decisions/teacher.md). Chosen on training scenes only."""


class PrivilegedTeacher:
    """`choose` a member per trial by a search in its world; `expert` carries it out."""

    def __init__(self, world: WorldConfig, family: tuple[PushPlan, ...] = TEACHER_FAMILY
                 ) -> None:
        self.world = world
        self.family = family
        self.experts = [PushExpert.from_plan(world, p) for p in family]
        self.rollouts = 0
        """Search rollouts so far (each one trial of the world)."""
        self.chosen: list[int] = []
        """The member chosen in each search (index into `family`; -1: none harvested)."""

    def choose(self, env, scenario: Scenario, seed: int) -> PushExpert:
        """The first member that harvests `scenario` at reset `seed` in `env` (reset once
        per member; the caller's trial resets it again)."""
        for k, ex in enumerate(self.experts):
            self.rollouts += 1
            if push_trial(env, scenario, seed, _acting(ex)).harvest:
                self.chosen.append(k)
                return ex
        self.chosen.append(-1)
        return self.experts[0]

    def shares(self) -> dict[str, float]:
        """How often each member was chosen (and none), for the logs."""
        n = max(1, len(self.chosen))
        c = np.bincount(np.asarray(self.chosen) + 1, minlength=len(self.family) + 1)
        return {"none": c[0] / n, **{f"m{k}": c[k + 1] / n for k in range(len(self.family))}}


def _acting(ex: PushExpert) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    return lambda obs: ex(obs["observation"])


def expert_for_trial(teacher: PrivilegedTeacher | None, world: WorldConfig
                     ) -> Callable[[object, Scenario, int], PushExpert]:
    """The push expert a DAgger trial is labelled by: the reactive tuned push (`teacher`
    None: `scripted`), or the privileged teacher's choice for that trial."""
    plain = PushExpert(world)
    if teacher is None:
        return lambda env, scenario, seed: plain
    return teacher.choose
