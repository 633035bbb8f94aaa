"""A push-bench trial: pushes under the vision-guided schedule, then a grasp (issue 20).

One trial: the options come from the vision-guided schedule (`env.vision_guided_option()`:
push while an obstacle is in the grasp's way — the ROI's under `band`), each push is the
policy under test until its sub-goal holds *as perceived* (`env.perceived_reached()`, the
world's `task.push_goal`), its step cap, or the trial's end; after the pushes (at most
`max_pushes`) the tuned scripted swallow replanned at every step (`teachers.experts.
SwallowExpert`) harvests from the hand-over state. So a trial's harvest measures the push
alone: the grasp is fixed and good.

Measured per push: its sub-goal in the true world and as perceived when it ended; per
trial: whether the hand-over (the state the swallow began from, after ≥ 1 push) lay in the
grasp's initiation set — the fitted `chain` test in the true world
(`env.in_initiation_set()`), whatever sub-goal the push was trained for — and the harvest.

The same rollout records training data: `on_push_step` sees every push step
(`PushStep`), so an RL arm stores transitions and DAgger stores expert labels from it
(`methods.imitation.push_arms`, `methods.imitation.dagger`); `evaluation.push_bench` scores it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vgpa_cli.teachers.experts import SwallowExpert
from vgpa_cli.policy.observation import scale_obs
from vgpa_cli.envs import rewards as R
from vgpa_cli.scenarios.model import Scenario

PUSH_CAP = 60
MAX_PUSHES = 3


@dataclass
class PushStep:
    """One push step, for a learner to store: observations in env units."""

    scenario: Scenario
    obs: dict[str, np.ndarray]
    action: np.ndarray
    next_obs: dict[str, np.ndarray]
    reward: float
    option_over: bool
    info: dict[str, Any]


@dataclass
class PushTrial:
    scenario_id: str
    level: str
    pushes: int = 0
    reached_true: int = 0
    reached_perceived: int = 0
    handover: bool = False
    """At least one push happened and the swallow began after it."""
    handover_in_set: bool = False
    harvest: bool = False
    failure: str | None = None
    push_steps: int = 0
    options: list[int] = field(default_factory=list)
    steps: int = 0
    """Control steps of the whole trial (pushes and grasp)."""
    sim_time_s: float = 0.0
    """Simulated time to the trial's end (s)."""


PushPolicy = Callable[[dict[str, np.ndarray]], np.ndarray]
"""A push's action from the env's observation dict (env units) — a learner scales it."""


def actor_policy(actor: Callable[[dict[str, np.ndarray]], np.ndarray]) -> PushPolicy:
    """A deterministic actor on scaled observations (leading axis 1) as a `PushPolicy`."""
    return lambda obs: actor({k: v[None] for k, v in scale_obs(obs).items()})


def push_trial(env, scenario: Scenario, seed: int, push: PushPolicy, *, swallow: bool = True,
               on_push_step: Callable[[PushStep], None] | None = None,
               on_push_start: Callable[[], None] | None = None,
               max_pushes: int = MAX_PUSHES, cap: int = PUSH_CAP,
               reset_options: dict[str, Any] | None = None, grasp: PushPolicy | None = None,
               on_grasp_step: Callable[[PushStep], None] | None = None,
               max_push_steps: int | None = None) -> PushTrial:
    """One bench trial (module doc). With `swallow=False` it stops at the hand-over (training
    needs only the pushes). `grasp` replaces the scripted swallow (a learner's grasp, or a
    DAgger mixture); `on_grasp_step` sees its steps as `on_push_step` sees the push's.
    `max_push_steps` ends the pushes after that many push steps in all (the last one's
    option over: an env-step budget's last trial)."""
    obs, info = env.reset(seed=seed, options={"scenario": scenario, **(reset_options or {})})
    rec = PushTrial(scenario.id, scenario.level)
    limit = max_push_steps if max_push_steps is not None else float("inf")
    while (rec.pushes < max_pushes and rec.push_steps < limit
           and env.vision_guided_option() == R.PUSH):
        env.set_option(R.PUSH)
        rec.pushes += 1
        rec.options.append(R.PUSH)
        if on_push_start is not None:
            on_push_start()
        obs = env.current_observation()
        steps, over = 0, False
        while not over:
            a = np.asarray(push(obs), dtype=np.float32)
            nxt, r, term, trunc, info = env.step(a)
            steps += 1
            rec.push_steps += 1
            rec.steps += 1
            rec.sim_time_s = float(info["sim_time"])
            perceived = env.perceived_reached()
            over = bool(perceived or steps >= cap or term or trunc or rec.push_steps >= limit)
            if on_push_step is not None:
                on_push_step(PushStep(scenario, obs, a, nxt, float(r), over, info))
            obs = nxt
            if term or trunc:
                rec.reached_true += int(info["is_success"])
                rec.reached_perceived += int(perceived)
                rec.harvest, rec.failure = bool(info["harvest_success"]), info["failure_reason"]
                return rec
        rec.reached_true += int(info["is_success"])
        rec.reached_perceived += int(perceived)
    if rec.pushes:
        rec.handover = True
        rec.handover_in_set = env.in_initiation_set()
    if not swallow:
        return rec
    env.set_option(R.GRASP)
    rec.options.append(R.GRASP)
    if grasp is None:
        expert = SwallowExpert(env.cfg)
        grasp = lambda o: expert(o["observation"])  # noqa: E731
    obs = env.current_observation()
    while True:
        a = np.asarray(grasp(obs), dtype=np.float32)
        nxt, r, term, trunc, info = env.step(a)
        rec.steps += 1
        rec.sim_time_s = float(info["sim_time"])
        if on_grasp_step is not None:
            on_grasp_step(PushStep(scenario, obs, a, nxt, float(r), bool(term or trunc), info))
        obs = nxt
        if term or trunc:
            rec.harvest, rec.failure = bool(info["harvest_success"]), info["failure_reason"]
            return rec
