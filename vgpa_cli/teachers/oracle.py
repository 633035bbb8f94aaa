"""The privileged planning oracle (docs/design.md §3, §5): the suite's ceiling, a demonstrator.

Never a method a robot could run: it reads the true world and searches, in a copy of the
world, a parametric family of push-then-grasp plans (`PushPlan`: how many pushes and of
which obstacles, push axis and direction, push height and distance, the swallow's offset and
speed). The copy is a second harvest env (its own PyBullet client, ground-truth observer, no
start jitter) loaded with exactly the world the trial's reset built, so a plan's rollout there
is the trial itself: the world is deterministic per scene × trial. The first plan that
harvests is then executed in the real trial, action by action, through the env's own 5-D
action interface (`step`), with its phases labelled push / grasp. The oracle never touches
the real world except through `step`, and the copy only through its resets and `step`.

Its search time is measured apart (`search_time`) and is not part of the harvest time.
With no plan that harvests, it executes the plan that lasted longest (the search's best
failure) and the trial fails.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from dataclasses import dataclass, field

import numpy as np

from vgpa_cli.teachers.scripted import DIRECT_PLAN, PlanController, PushPlan
from vgpa_cli.config import FruitConfig, WorldConfig

ORACLE_VERSION = 1
"""Bump when the plan family or its order changes: certificates name the version."""


def plan_family() -> list[PushPlan]:
    """The plans the oracle tries, in order: direct picking, then the product of the push
    parameters, the values that harvested most often on the training suite first (the last
    axis varies fastest), then a swallow that starts off-axis. The family is the oracle's
    own constant, not the tuned baseline's: re-tuning `scripted-push` changes no
    certificate."""
    grid = itertools.product(
        ("x", "y"),                # axis
        ("away", "across"),        # direction
        (0.0, 0.5),                # rim height, obstacle radii above its centre
        (0.012, 0.002),            # overshoot past the band's middle (m)
        (0.024, 0.040),            # push only obstacles nearer the axis than this (m)
        ("all", "reachable"),      # which ROI obstacles
        (0.5, 0.25),               # rise speed
    )
    plans = [DIRECT_PLAN]
    for axis, direction, rim, overshoot, within, targets, rise in grid:
        plans.append(PushPlan(axis=axis, direction=direction, rim=rim, overshoot=overshoot,
                              push_within=within, targets=targets, rise_speed=rise))
    plans += [dataclasses.replace(p, swallow_offset=0.008) for p in plans[:3]]
    seen: set[PushPlan] = set()
    return [p for p in plans if not (p in seen or seen.add(p))]


@dataclass
class SearchResult:
    solved: bool
    plan: PushPlan | None
    """The plan that harvested (None if none did)."""
    rollouts: int
    """Plans tried (rollouts in the copy of the world)."""
    actions: list[np.ndarray] = field(default_factory=list)
    """The executed plan's actions, step by step."""
    options: list[int] = field(default_factory=list)
    """The option each action plays (0 push, 1 grasp)."""

    def certificate(self, trial: int) -> dict:
        return {"trial": int(trial), "solved": bool(self.solved),
                "plan": None if self.plan is None else self.plan.to_dict(),
                "rollouts": int(self.rollouts)}


class Planner:
    """The copy of the world and the search in it. One per real env configuration."""

    def __init__(self, cfg: WorldConfig, max_steps: int,
                 family: list[PushPlan] | None = None) -> None:
        from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
        from vgpa_cli.envs.observers import GroundTruth

        task = dataclasses.replace(cfg.task, start_jitter=0.0)  # the trial's own start, as is
        self.cfg = dataclasses.replace(cfg, task=task)
        self.family = family or plan_family()
        self.copy: StrawberryHarvestEnv | None = None
        self._make = lambda scenario: StrawberryHarvestEnv(
            scenarios=[scenario], world_config=self.cfg, observer=GroundTruth(),
            max_steps=max_steps)

    def rollout(self, scenario, plan: PushPlan, fruit: FruitConfig | None = None,
                ) -> tuple[bool, list[np.ndarray], list[int]]:
        """Run `plan` in the copy on the world a trial's reset built: its `scenario` (start
        jitter and any shifted fruit included) and its peduncles' `fruit` config."""
        if self.copy is None:
            self.copy = self._make(scenario)
        env = self.copy
        obs, _ = env.reset(options={"scenario": scenario, "fruit": fruit})
        ctrl = PlanController(plan, name="oracle-plan", privileged=True)
        ctrl.begin_trial(env)
        actions: list[np.ndarray] = []
        options: list[int] = []
        while True:
            a = ctrl.act(env, obs)
            actions.append(a)
            options.append(env.option)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                return bool(info["harvest_success"]), actions, options

    def search(self, scenario, fruit: FruitConfig | None = None) -> SearchResult:
        """The first plan of the family that harvests `scenario` (see `rollout`)."""
        best: tuple[list[np.ndarray], list[int]] | None = None
        for n, plan in enumerate(self.family, start=1):
            ok, actions, options = self.rollout(scenario, plan, fruit)
            if ok:
                return SearchResult(True, plan, n, actions, options)
            if best is None or len(actions) > len(best[0]):
                best = (actions, options)
        assert best is not None
        return SearchResult(False, None, len(self.family), *best)

    def close(self) -> None:
        if self.copy is not None:
            self.copy.close()
            self.copy = None


class Oracle:
    """`Controller` of the evaluation protocol: search at the trial's start, then replay."""

    name = "oracle"
    privileged = True

    def __init__(self, family: list[PushPlan] | None = None) -> None:
        self.family = family
        self.planner: Planner | None = None
        self._planner_key: tuple | None = None
        self.search_time = 0.0
        self.result: SearchResult | None = None

    def planner_for(self, env) -> Planner:
        key = (id(env), env.max_steps)
        if self.planner is None or self._planner_key != key:
            if self.planner is not None:
                self.planner.close()
            self.planner = Planner(env.cfg, env.max_steps, self.family)
            self._planner_key = key
        return self.planner

    def begin_trial(self, env) -> None:
        t0 = time.perf_counter()
        self.result = self.planner_for(env).search(env.world.scenario, env.world.fruit_cfg)
        self.search_time = time.perf_counter() - t0
        self.k = 0
        self.option: int | None = None

    def act(self, env, obs) -> np.ndarray:
        assert self.result is not None, "begin_trial first"
        if self.k >= len(self.result.actions):  # the plan has run out: hold still
            return np.zeros(5, dtype=np.float32)
        option = self.result.options[self.k]
        if option != self.option:
            self.option = option
            env.set_option(option)
        a = self.result.actions[self.k]
        self.k += 1
        return a

    def close(self) -> None:
        if self.planner is not None:
            self.planner.close()
