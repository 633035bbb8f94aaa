"""The scripted push and swallow as reactive experts: one action from the current observation.

`PlanController` runs the tuned push as a list of waypoints planned once per push, so what
it does at a state depends on where it came from (its plan, its phase, its step counters).
A learner that reads only the observation cannot imitate that exactly, and DAgger needs an
expert it can ask at *any* state the learner visits (Ross et al. 2011). `push_expert_action`
is the same push replanned from the current world at every step: the phase is read off the
geometry of the cup, the handled obstacle and the target, never remembered. It reads exactly
what π_push's actor reads (the observation vector, `OBS_LAYOUT`, in env units), so a
policy that matches it everywhere does what it does.

The push is the tuned `scripted-push`'s linear push: from beside the handled obstacle on the
axis' side (reached from below, clear of the fruit), rim at its centre height (at most just
under the target), along x away from the axis until it is `overshoot` past the middle of
Eq. 8's band, then in under the target at that height, the wall holding it out.

The push ends where the swallow begins: the cup under the target, the obstacle held out by
its wall — the grasp's initiation set (`envs.chaining`). `SwallowExpert` is the tuned
swallow the same way: beneath the target at a height clear of the fruit, then straight up
onto it. Both are scripted: they teach (`methods.imitation.bc`), they never act in a learnt
method's evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vgpa_cli.teachers.scripted import (
    CLEARANCE, NOMINAL_OBSTACLE_RADIUS, NOMINAL_TARGET_RADIUS, TUNED_PUSH_PLAN,
)
from vgpa_cli.config import WorldConfig
from vgpa_cli.policy.observation import OBS_LAYOUT, observed_obstacles

NEAR = 0.004
"""A waypoint's coordinate counts as reached within this (m)."""
LINE_BELOW = 0.008
"""While pushing, the cup keeps its height unless it falls this far below the obstacle's
centre height: a pushed fruit swings up on its stem as it goes out, and the plan pushes at
the height it began at (m)."""
RIM_MARGIN = 0.003
"""In contact, the rim may be this far below the obstacle's (nominal) bottom and still push
it: its true radius is unknown, and it rises as it swings out."""


@dataclass(frozen=True)
class PushExpert:
    """The reactive push of the module doc, with the tuned push's parameters; `direction`,
    `rim` and `overshoot` are the push family's (`teachers.scripted.PushPlan`) — the
    privileged teacher (`teachers.privileged`) chooses among them per trial."""

    cfg: WorldConfig
    push_within: float = TUNED_PUSH_PLAN.push_within
    overshoot: float = TUNED_PUSH_PLAN.overshoot
    push_speed: float = TUNED_PUSH_PLAN.push_speed
    approach_speed: float = 1.0
    direction: str = TUNED_PUSH_PLAN.direction
    """`away` from the target's axis, or `across`: from the far side, under the target."""
    rim: float = TUNED_PUSH_PLAN.rim
    """The rim pushes this many (nominal) obstacle radii above the obstacle's centre."""

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return push_expert_action(observation, self)

    @classmethod
    def from_plan(cls, cfg: WorldConfig, plan) -> PushExpert:
        """The reactive push with a `PushPlan`'s parameters (its axis must be `x`)."""
        return cls(cfg, push_within=plan.push_within, overshoot=plan.overshoot,
                   push_speed=plan.push_speed, direction=plan.direction, rim=plan.rim)


def _toward(c: np.ndarray, goal: np.ndarray, speed: float, max_t: float) -> np.ndarray:
    e = goal - c
    n = float(np.linalg.norm(e))
    cap = speed * max_t
    if n > cap:
        e = e * (cap / n)
    return np.clip(e / max_t, -1.0, 1.0)


def push_direction(h: np.ndarray, others: list[np.ndarray]) -> float:
    """Along x, away from the target's axis; an obstacle right under it goes to the side with
    fewer other fruit (`PlanController.push_direction`)."""
    if abs(h[0]) > 0.004:
        return float(np.sign(h[0]))
    load = sum(np.sign(q[0]) for q in others if abs(q[0]) > 0.004)
    return -1.0 if load > 0 else 1.0


def push_expert_action(o: np.ndarray, ex: PushExpert) -> np.ndarray:
    """The expert's 5-D action in [−1, 1] for the observation vector `o` (env units)."""
    cfg = ex.cfg
    max_t = cfg.action.max_translation
    max_r = math.radians(cfg.action.max_rotation_deg)
    rim_above = cfg.gripper.ee_below_rim
    outer = cfg.gripper.outer_radius
    c = np.asarray(o[OBS_LAYOUT["ee_minus_target"]], dtype=float)
    a = np.zeros(5, dtype=np.float32)
    a[3:5] = np.clip(-np.asarray(o[OBS_LAYOUT["roll_pitch"]], dtype=float) / max_r, -1, 1)
    obstacles = observed_obstacles(o)
    top_rim = -NOMINAL_TARGET_RADIUS - CLEARANCE  # higher, the rim would lift the target
    bottoms = [-NOMINAL_TARGET_RADIUS] + [q[2] - NOMINAL_OBSTACLE_RADIUS for q in obstacles]
    z_low = min(bottoms) - CLEARANCE - rim_above  # rim below every fruit
    if o[OBS_LAYOUT["handled_present"]][0] < 0.5:  # nothing to push: wait beneath the target
        a[:3] = _toward(c, np.array([0.0, 0.0, min(c[2], z_low)]), ex.approach_speed, max_t)
        return a
    h = np.asarray(o[OBS_LAYOUT["handled_minus_target"]], dtype=float)
    others = [q for q in obstacles if float(np.linalg.norm(q - h)) > 1e-4]
    r_o = NOMINAL_OBSTACLE_RADIUS
    z_push = min(h[2] + ex.rim * r_o, top_rim) - rim_above
    d = push_direction(h, others)
    if ex.direction == "across":
        d = -d
    behind = d * (h[0] - c[0])  # how far the cup is behind the obstacle on the push line
    # on the push line: level with the obstacle's near side, the rim about its centre height
    # (a pushed fruit swings up on its stem; the push keeps its own height, as the plan does)
    rim = c[2] + rim_above
    # the rim can push it: at its push height before contact; in contact, anywhere above
    # its bottom (it swings up on its stem as it goes out)
    contact = behind < outer + r_o + NEAR
    low = h[2] - r_o - RIM_MARGIN if contact else z_push + rim_above - NEAR
    level = low <= rim <= z_push + rim_above + NEAR
    on_line = abs(c[1] - h[1]) < 2 * NEAR and level
    pushing = on_line and behind > outer + r_o - 0.010
    end = d * (0.5 * sum(cfg.task.push_band) + ex.overshoot - outer - r_o)  # cup's x at the end
    if d * c[0] >= d * end - NEAR and on_line or (
            d * h[0] >= cfg.task.push_band[1] and level):
        # pushed: slide in under the target at the push height, holding it out
        a[:3] = _toward(c, np.array([end, 0.0, max(c[2], z_push - LINE_BELOW)]),
                        ex.push_speed, max_t)
    elif pushing:  # on the line behind it: push along x
        a[:3] = _toward(c, np.array([end, h[1], max(c[2], z_push - LINE_BELOW)]),
                        ex.push_speed, max_t)
    else:  # get behind it: down clear of the fruit, across, up to its centre height
        start = np.array([h[0] - d * (outer + r_o + CLEARANCE), h[1], z_push])
        a[:3] = _approach(c, start, z_low, ex.approach_speed, max_t)
    return a


def _approach(c: np.ndarray, goal: np.ndarray, z_low: float, speed: float, max_t: float,
              rise_speed: float | None = None) -> np.ndarray:
    """Towards `goal` without sweeping through fruit: far off in x-y, first down to `z_low`,
    then across at that height, then straight up."""
    if math.hypot(goal[0] - c[0], goal[1] - c[1]) > NEAR:
        if c[2] > z_low + NEAR:
            return _toward(c, np.array([c[0], c[1], z_low]), 1.0, max_t)
        return _toward(c, np.array([goal[0], goal[1], min(c[2], z_low)]), 1.0, max_t)
    return _toward(c, goal, rise_speed or speed, max_t)


@dataclass(frozen=True)
class SwallowExpert:
    """The tuned swallow, reactive: off the target's axis, go beneath it at a height clear of
    every fruit; on the axis (or already rising close to it), rise onto the target."""

    cfg: WorldConfig
    rise_speed: float = TUNED_PUSH_PLAN.rise_speed
    approach_speed: float = 1.0

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return swallow_expert_action(observation, self)


ON_AXIS = 0.003
"""The swallow rises once the cup is this close to beneath the target (m)..."""
RISING_AXIS = 0.008
"""...and keeps rising while within this, once above the fruit's bottoms: contact pushes a
rising cup aside by a few mm, and dropping back down for it would lose the swallow."""


def swallow_expert_action(o: np.ndarray, ex: SwallowExpert) -> np.ndarray:
    """The swallow's 5-D action for the observation vector `o` (env units)."""
    cfg = ex.cfg
    max_t = cfg.action.max_translation
    max_r = math.radians(cfg.action.max_rotation_deg)
    c = np.asarray(o[OBS_LAYOUT["ee_minus_target"]], dtype=float)
    a = np.zeros(5, dtype=np.float32)
    a[3:5] = np.clip(-np.asarray(o[OBS_LAYOUT["roll_pitch"]], dtype=float) / max_r, -1, 1)
    obstacles = observed_obstacles(o)
    bottoms = [-NOMINAL_TARGET_RADIUS] + [q[2] - NOMINAL_OBSTACLE_RADIUS for q in obstacles]
    z_low = min(bottoms) - CLEARANCE - cfg.gripper.ee_below_rim
    off = math.hypot(c[0], c[1])
    if off <= ON_AXIS or (off <= RISING_AXIS and c[2] > z_low + NEAR):
        a[:3] = _toward(c, np.zeros(3), ex.rise_speed, max_t)
    else:
        a[:3] = _toward(c, np.array([0.0, 0.0, min(c[2], z_low)]), ex.approach_speed, max_t)
    return a


class ExpertController:
    """An expert as an evaluation `Controller` of one option (the push bench's swallow, a
    DAgger expert's own rollouts): it labels its option and acts from the observation."""

    def __init__(self, expert_cls, option: int | None = None) -> None:
        from vgpa_cli.envs import rewards as R

        self.expert_cls = expert_cls
        self.option = R.GRASP if expert_cls is SwallowExpert else R.PUSH
        if option is not None:
            self.option = option
        self.name = f"expert-{R.OPTION_NAMES[self.option]}"
        self.expert = None

    def begin_trial(self, env) -> None:
        self.expert = self.expert_cls(env.cfg)

    def act(self, env, obs) -> np.ndarray:
        if env.option != self.option:
            env.set_option(self.option)

            obs = env.current_observation()
        return self.expert(obs["observation"])
