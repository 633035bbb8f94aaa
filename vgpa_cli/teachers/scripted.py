"""The scripted controllers of Table I: `direct` picking, `scripted-push`, and the plan family
the privileged `oracle` searches (`teachers/oracle.py`).

All of them act through the env's 5-D end-effector action like any learned policy: no
teleports. What they know of the world comes through a `View` (`sense`):

- `direct` and `scripted-push` see only the perception in use: the cup's pose relative to the
  perceived target from `obs["observation"]` (`OBS_LAYOUT`) and the perceived fruit centres from
  `env.perceived`; they never read `env.world_state`. Fruit sizes are not perceived (a detector
  gives centres), so they assume the largest sizes the generator draws (`NOMINAL_*`), as a
  robot assumes its crop's sizes. Everything is planned in the frame of the perceived target,
  so a perception error moves the whole plan with it, as on a robot.
- the oracle's plans read the true world (`privileged=True`): true centres and radii.

A plan is a `PushPlan`: for each obstacle in the ROI (those the rim can reach under the target,
or all of them), a linear push along x or y — away from the target's axis or across it — with
the rim at the obstacle's centre height plus `rim` radii, past Eq. 8's band by `overshoot`,
the cup finishing almost under the target with its wall holding the obstacle out; then the
swallow: beneath the target (offset by `swallow_offset`), rise onto it at `rise_speed`.
`direct` is the plan with no pushes. The controllers label their phases with the option they
play (`env.set_option`: push while pushing, grasp while swallowing), which changes only the
observation's goal fields, so a recorded trial reads as an option-labelled demonstration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from vgpa_cli.envs import rewards as R
from vgpa_cli.policy.observation import OBS_LAYOUT
from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.roi import obstacles_in_roi

NOMINAL_TARGET_RADIUS = 0.017
"""Largest ripe-fruit radius the generator draws (34 mm diameter)."""
NOMINAL_OBSTACLE_RADIUS = 0.012
"""A large unripe fruit (the generator draws 18–26 mm diameters)."""
CLEARANCE = 0.005
"""Margin kept between the cup rim and a fruit it must pass under (m)."""
REACHED = 0.002
"""A waypoint is reached within this distance (m)."""
PHASE_STEPS = 45
"""A phase that has not reached its waypoint in this many steps gives up (the cup is held by
contact); the plan moves on rather than pressing on for ever."""


@dataclass(frozen=True)
class PushPlan:
    """One member of the push-then-grasp family (all lengths in m)."""

    pushes: int = 3
    """At most this many pushes before the swallow (0: direct picking)."""
    axis: str = "x"
    """Push along the gutter (`x`, the paper's Eq. 8 direction) or across it (`y`)."""
    direction: str = "away"
    """`away` from the target's axis (an obstacle right under it goes to the side with fewer
    other fruit), or `across`: the other way, passing under the target to the far side."""
    rim: float = 0.5
    """The rim pushes at the obstacle's centre height plus this many obstacle radii."""
    overshoot: float = 0.002
    """Push this far past the middle of Eq. 8's band: a pushed fruit springs back a little."""
    targets: str = "reachable"
    """`reachable`: only ROI obstacles whose bottom the rim can reach while staying under the
    target (side fruit at mid height are left to the swallow, whose wall lifts them aside);
    `all`: every ROI obstacle, the rim capped just under the target."""
    push_within: float = 0.040
    """Push only obstacles whose centre hangs closer than this to the target's axis (m): the
    ROI's 40 mm pushes everything in it; less leaves the off-axis ones, which the rising wall
    deflects, to the swallow."""
    rise_speed: float = 0.5
    """The swallow's rise, as a fraction of the 10 mm per step limit."""
    swallow_offset: float = 0.0
    """The swallow starts this far off the target's axis, away from the nearest remaining
    obstacle, and rises diagonally onto the target."""
    push_speed: float = 0.4
    """The push's speed, as a fraction of the 10 mm per step limit."""

    def __post_init__(self) -> None:
        if self.axis not in ("x", "y") or self.direction not in ("away", "across") or \
                self.targets not in ("reachable", "all") or self.pushes < 0:
            raise VgpaError(f"bad push plan {self}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PushPlan:
        return cls(**d)


DIRECT_PLAN = PushPlan(pushes=0)
"""The paper's baseline: beneath the target at the starting height, straight up."""

TUNED_PUSH_PLAN = PushPlan(rim=0.0, overshoot=0.012, push_within=0.024, targets="all")
"""The `scripted-push` baseline's parameters, chosen on the training suite only: the best of
96 plans on `scenarios/train` × 3 trials, state perception, 94.0 % (slight 100, moderate 100,
dense 81.8; `benchmarks/tune_scripted_push.py`, docs/decisions/teacher.md). Before tuning
(rim half a radius up, 2 mm overshoot, every ROI obstacle the rim reaches): 81.7 % there."""


@dataclass
class View:
    """What a controller knows at one step, in the target's frame (m)."""

    rel: np.ndarray
    """p_ee − p_target."""
    roll_pitch: np.ndarray
    obstacles: list[np.ndarray]
    """Obstacle centres − target centre."""
    target_radius: float
    obstacle_radii: list[float]


def sense(env, obs, privileged: bool = False) -> View:
    """The perceived view (the observation and `env.perceived`), or with `privileged` the
    true one (`env.world_state`, true radii)."""
    if privileged:
        s = env.world_state
        t = s.target.position
        return View(rel=s.ee - t, roll_pitch=np.array([s.roll, s.pitch]),
                    obstacles=[o.position - t for o in s.obstacles],
                    target_radius=s.target.radius, obstacle_radii=[o.radius for o in s.obstacles])
    o = obs["observation"]
    p = env.perceived
    t = np.asarray(p.target, dtype=float)
    obstacles = [np.asarray(q, dtype=float) - t for q in p.obstacles]
    return View(rel=np.asarray(o[OBS_LAYOUT["ee_minus_target"]], dtype=float),
                roll_pitch=np.asarray(o[OBS_LAYOUT["roll_pitch"]], dtype=float),
                obstacles=obstacles, target_radius=NOMINAL_TARGET_RADIUS,
                obstacle_radii=[NOMINAL_OBSTACLE_RADIUS] * len(obstacles))


@dataclass
class _Waypoint:
    goal: np.ndarray
    """Wanted p_ee − p_target (m)."""
    speed: float
    """Fraction of the 10 mm per step translation limit."""
    option: int = R.PUSH
    """The option this phase plays (push or grasp), for the env's goal fields."""
    track: bool = False
    """Final swallow: never 'reached'; the trial ends it."""


def _move(rel: np.ndarray, roll_pitch: np.ndarray, wp: _Waypoint, max_t: float,
          max_r: float) -> np.ndarray:
    """Proportional step toward the waypoint, capped at its speed, the cup kept upright."""
    e = wp.goal - rel
    cap = wp.speed * max_t
    n = float(np.linalg.norm(e))
    if n > cap:
        e = e * (cap / n)
    a = np.zeros(5, dtype=np.float32)
    a[:3] = np.clip(e / max_t, -1.0, 1.0)
    a[3:5] = np.clip(-np.asarray(roll_pitch) / max_r, -1.0, 1.0)
    return a


class PlanController:
    """Runs a `PushPlan` as waypoints in the target's frame, re-planning after each push from
    what it then sees (closed loop)."""

    approach_speed = 1.0

    def __init__(self, plan: PushPlan = TUNED_PUSH_PLAN, name: str = "scripted-push",
                 privileged: bool = False, label_options: bool = True) -> None:
        self.plan_params = plan
        self.name = name
        self.privileged = privileged
        self.label_options = label_options

    def begin_trial(self, env) -> None:
        self.plan: list[_Waypoint] = []
        self.steps_in_phase = 0
        self.started = False
        self.pushes = 0
        self.option: int | None = None
        cfg = env.cfg
        self.max_t = cfg.action.max_translation
        self.max_r = np.radians(cfg.action.max_rotation_deg)
        self.rim_above_ee = cfg.gripper.ee_below_rim
        self.outer_radius = cfg.gripper.outer_radius
        self.task = cfg.task

    def act(self, env, obs) -> np.ndarray:
        view = sense(env, obs, self.privileged)
        if not self.started:
            self.started = True
            self.replan(view)
        while True:
            wp = self.plan[0]
            if wp.track:
                break
            done = float(np.linalg.norm(wp.goal - view.rel)) < REACHED
            if done or self.steps_in_phase >= PHASE_STEPS:
                self.plan.pop(0)
                self.steps_in_phase = 0
                if not self.plan:
                    self.replan(view)
                continue
            break
        wp = self.plan[0]
        if self.label_options and wp.option != self.option:
            self.option = wp.option
            env.set_option(wp.option)
        self.steps_in_phase += 1
        return _move(view.rel, view.roll_pitch, wp, self.max_t, self.max_r)

    # ------------------------------------------------------------------ planning
    def safe_height(self, view: View) -> float:
        """An ee height (target frame) with the rim below every known fruit's bottom."""
        bottoms = [-view.target_radius] + [q[2] - r for q, r in
                                           zip(view.obstacles, view.obstacle_radii)]
        return min(view.rel[2], min(bottoms) - CLEARANCE - self.rim_above_ee)

    def swallow(self, view: View) -> list[_Waypoint]:
        """Beneath the target (at a height clear of the fruit), then rise onto it."""
        p = self.plan_params
        off = np.zeros(2)
        if p.swallow_offset > 0 and view.obstacles:
            near = min(view.obstacles, key=lambda q: float(np.hypot(q[0], q[1])))
            lateral = near[:2] / max(float(np.hypot(near[0], near[1])), 1e-6)
            off = -lateral * p.swallow_offset
        if p.pushes == 0:  # direct picking: beneath at the starting height, no detour
            z = view.rel[2]
        else:
            far = float(np.hypot(*(view.rel[:2] - off))) > REACHED
            z = min(view.rel[2], self.safe_height(view)) if far else view.rel[2]
        return [_Waypoint(np.array([off[0], off[1], z]), self.approach_speed, R.GRASP),
                _Waypoint(np.zeros(3), p.rise_speed, R.GRASP, track=True)]

    def push_targets(self, view: View) -> list[int]:
        """The ROI obstacles this plan pushes, nearest the target's axis first."""
        inside = [i for i in obstacles_in_roi(np.zeros(3), view.obstacles, self.task)
                  if float(np.hypot(*view.obstacles[i][:2])) < self.plan_params.push_within]
        if self.plan_params.targets == "all":
            return inside
        top_rim = -view.target_radius - CLEARANCE
        return [i for i in inside
                if view.obstacles[i][2] - view.obstacle_radii[i] < top_rim - CLEARANCE]

    def replan(self, view: View) -> None:
        p = self.plan_params
        todo = self.push_targets(view)
        if self.pushes >= p.pushes or not todo:
            self.plan = self.swallow(view)
            return
        self.pushes += 1
        i = todo[0]
        q, r_o = view.obstacles[i], view.obstacle_radii[i]
        ax = 0 if p.axis == "x" else 1
        other = 1 - ax
        d = self.push_direction(q, [o for j, o in enumerate(view.obstacles) if j != i], ax)
        if p.direction == "across":
            d = -d
        # the rim may rise to just under the target; higher, it would lift the target too
        top_rim = -view.target_radius - CLEARANCE
        z_push = min(q[2] + p.rim * r_o, top_rim) - self.rim_above_ee
        z_low = self.safe_height(view)
        band_mid = 0.5 * sum(self.task.push_band)
        start = q[ax] - d * (self.outer_radius + r_o + CLEARANCE)
        end = d * (band_mid + p.overshoot - self.outer_radius - r_o)

        def at(a: float, b: float, z: float) -> np.ndarray:
            v = np.zeros(3)
            v[ax], v[other], v[2] = a, b, z
            return v

        fast, slow = self.approach_speed, p.push_speed
        self.plan = [
            _Waypoint(np.array([view.rel[0], view.rel[1], z_low]), fast),  # drop clear
            _Waypoint(at(start, q[other], z_low), fast),                   # beside it
            _Waypoint(at(start, q[other], z_push), fast),                  # up to it
            _Waypoint(at(end, q[other], z_push), slow),                    # linear push
            _Waypoint(at(end, 0.0, z_push), slow),                         # under the target
        ]

    @staticmethod
    def push_direction(q: np.ndarray, others: list[np.ndarray], axis: int = 0) -> float:
        """Along `axis`, away from the target's axis; an obstacle right under it goes to the
        side with fewer other fruit."""
        if abs(q[axis]) > 0.004:
            return float(np.sign(q[axis]))
        load = sum(np.sign(o[axis]) for o in others if abs(o[axis]) > 0.004)
        return -1.0 if load > 0 else 1.0


class ScriptedSwallow(PlanController):
    """The tuned plan's swallow alone, from wherever the trial is: beneath the perceived
    target (at a height clear of the fruit when it must move across), then up onto it. What
    the push bench and the initiation-set measurement put after a push: a grasp whose
    success depends only on the state it is handed."""

    def __init__(self, plan: PushPlan = TUNED_PUSH_PLAN) -> None:
        super().__init__(plan, name="scripted-swallow")

    def act(self, env, obs) -> np.ndarray:
        if not self.started:
            self.started = True
            self.pushes = self.plan_params.pushes  # no pushes left: only the swallow
            self.plan = self.swallow(sense(env, obs, self.privileged))
        return super().act(env, obs)


def DirectPicking() -> PlanController:  # noqa: N802 - a baseline's constructor by its name
    """The paper's baseline: beneath the perceived target, then straight up to swallow it."""
    return PlanController(DIRECT_PLAN, name="direct")


def ScriptedPush() -> PlanController:  # noqa: N802
    """Rule-based linear pushes of the ROI obstacles (Xiong-style), then the swallow."""
    return PlanController(TUNED_PUSH_PLAN, name="scripted-push")
