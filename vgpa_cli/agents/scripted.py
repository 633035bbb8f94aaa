"""The scripted baselines of Table I: `direct` picking and `scripted-push` (DESIGN §5).

Both act through the env's 5-D end-effector action like any learned policy: no teleports, and
no knowledge beyond the perception in use. They read the cup's pose relative to the perceived
target from `obs["observation"]` (`OBS_LAYOUT`) and the perceived fruit centres from
`env.perceived`; they never read `env.world_state`. Everything is planned in the frame of the
perceived target, so a perception error moves the whole plan with it, as on a robot.

- `direct` (the paper's baseline): go beneath the perceived target, rise and swallow it.
- `scripted-push` (in the spirit of Xiong's obstacle separation): for each perceived obstacle
  in the ROI that hangs low enough for the cup wall to reach under the target, a linear push
  along the gutter (x) to Eq. 8's band, the cup finishing almost under the target with its
  wall holding the obstacle out; then the same swallow.

Fruit sizes are not perceived (a detector gives centres); the controllers assume the largest
sizes the scenario generator draws (`NOMINAL_*`), as a robot would assume its crop's sizes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpa_cli.envs.harvest_env import OBS_LAYOUT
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


@dataclass
class _Waypoint:
    goal: np.ndarray
    """Wanted p_ee − p_target (m)."""
    speed: float
    """Fraction of the 10 mm per step translation limit."""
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


class _WaypointController:
    """Runs a list of waypoints in the perceived target's frame; subclasses plan them."""

    name = "scripted"
    rise_speed = 0.5
    approach_speed = 1.0

    def begin_trial(self, env) -> None:
        self.plan: list[_Waypoint] = []
        self.steps_in_phase = 0
        self.started = False
        cfg = env.cfg
        self.max_t = cfg.action.max_translation
        self.max_r = np.radians(cfg.action.max_rotation_deg)
        self.rim_above_ee = cfg.gripper.ee_below_rim
        self.outer_radius = cfg.gripper.outer_radius
        self.task = cfg.task

    def act(self, env, obs) -> np.ndarray:
        o = obs["observation"]
        rel = np.asarray(o[OBS_LAYOUT["ee_minus_target"]], dtype=float)
        rp = np.asarray(o[OBS_LAYOUT["roll_pitch"]], dtype=float)
        if not self.started:
            self.started = True
            self.replan(env, rel)
        while True:
            wp = self.plan[0]
            if wp.track:
                break
            done = float(np.linalg.norm(wp.goal - rel)) < REACHED
            if done or self.steps_in_phase >= PHASE_STEPS:
                self.plan.pop(0)
                self.steps_in_phase = 0
                if not self.plan:
                    self.replan(env, rel)
                continue
            break
        self.steps_in_phase += 1
        return _move(rel, rp, self.plan[0], self.max_t, self.max_r)

    # ------------------------------------------------------------------ shared pieces
    def perceived_obstacles(self, env) -> list[np.ndarray]:
        """Perceived obstacle centres relative to the perceived target."""
        p = env.perceived
        t = np.asarray(p.target, dtype=float)
        return [np.asarray(q, dtype=float) - t for q in p.obstacles]

    def safe_height(self, rel: np.ndarray, obstacles: list[np.ndarray]) -> float:
        """An ee height (target frame) with the rim below every perceived fruit's bottom."""
        bottoms = [-NOMINAL_TARGET_RADIUS] + [q[2] - NOMINAL_OBSTACLE_RADIUS for q in obstacles]
        return min(rel[2], min(bottoms) - CLEARANCE - self.rim_above_ee)

    def swallow(self, rel: np.ndarray, obstacles: list[np.ndarray]) -> list[_Waypoint]:
        """Beneath the target (at a height clear of the fruit), then rise onto it."""
        z = min(rel[2], self.safe_height(rel, obstacles)) if np.hypot(*rel[:2]) > REACHED \
            else rel[2]
        return [_Waypoint(np.array([0.0, 0.0, z]), self.approach_speed),
                _Waypoint(np.zeros(3), self.rise_speed, track=True)]

    def replan(self, env, rel: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class DirectPicking(_WaypointController):
    """The paper's baseline: beneath the perceived target, then straight up to swallow it."""

    name = "direct"

    def replan(self, env, rel: np.ndarray) -> None:
        # beneath at the starting height: the cup starts below the cluster and never detours
        self.plan = [_Waypoint(np.array([0.0, 0.0, rel[2]]), self.approach_speed),
                     _Waypoint(np.zeros(3), self.rise_speed, track=True)]


class ScriptedPush(_WaypointController):
    """Rule-based linear pushes of the reachable ROI obstacles along x, then the swallow."""

    name = "scripted-push"
    push_speed = 0.4
    max_pushes = 3
    overshoot = 0.002
    """Push the obstacle this far past the middle of Eq. 8's band: it springs back a little."""

    def begin_trial(self, env) -> None:
        super().begin_trial(env)
        self.pushes = 0

    def replan(self, env, rel: np.ndarray) -> None:
        obstacles = self.perceived_obstacles(env)
        target = np.zeros(3)
        inside = obstacles_in_roi(target, obstacles, self.task)
        # the rim may rise to just under the target; an obstacle whose bottom is above that
        # cannot be pushed sideways without lifting the target too: the swallow must cope
        top_rim = -NOMINAL_TARGET_RADIUS - CLEARANCE
        reachable = [i for i in inside
                     if obstacles[i][2] - NOMINAL_OBSTACLE_RADIUS < top_rim - CLEARANCE]
        if self.pushes >= self.max_pushes or not reachable:
            self.plan = self.swallow(rel, obstacles)
            return
        self.pushes += 1
        q = obstacles[reachable[0]]
        d = self.push_direction(q, [o for j, o in enumerate(obstacles) if j != reachable[0]])
        r_o = NOMINAL_OBSTACLE_RADIUS
        rim = min(q[2] + 0.5 * r_o, top_rim)
        z_push = rim - self.rim_above_ee
        z_low = self.safe_height(rel, obstacles)
        band_mid = 0.5 * sum(self.task.push_band)
        x_start = q[0] - d * (self.outer_radius + r_o + CLEARANCE)
        x_end = d * (band_mid + self.overshoot - self.outer_radius - r_o)
        self.plan = [
            _Waypoint(np.array([rel[0], rel[1], z_low]), self.approach_speed),  # drop clear
            _Waypoint(np.array([x_start, q[1], z_low]), self.approach_speed),   # beside it
            _Waypoint(np.array([x_start, q[1], z_push]), self.approach_speed),  # up to it
            _Waypoint(np.array([x_end, q[1], z_push]), self.push_speed),        # linear push
            _Waypoint(np.array([x_end, 0.0, z_push]), self.push_speed),         # under target
        ]

    @staticmethod
    def push_direction(q: np.ndarray, others: list[np.ndarray]) -> float:
        """Along x, away from the target's axis; an obstacle right under it goes to the
        side with fewer other fruit."""
        if abs(q[0]) > 0.004:
            return float(np.sign(q[0]))
        load = sum(np.sign(o[0]) for o in others if abs(o[0]) > 0.004)
        return -1.0 if load > 0 else 1.0


BASELINES = {"direct": DirectPicking, "scripted-push": ScriptedPush}


def make_baseline(name: str):
    """A fresh scripted controller by its Table I name."""
    if name not in BASELINES:
        raise VgpaError(f"unknown baseline '{name}' ({', '.join(BASELINES)})")
    return BASELINES[name]()
