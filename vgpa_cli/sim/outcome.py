"""Harvest success and the one failure reason of a trial (docs/design.md §2).

A trial succeeds when, within `max_steps` control steps, the cup captures the target
(‖p_target − p_ee‖ ≤ 10 mm, Eq. 9, with tilt ≤ 10°, Eq. 10), no unripe fruit's centre is in
the cavity at that moment, and no fruit felt more than 10 N from the cup during the trial.
Checks are ordered so that a trial records exactly one reason: a world that went unstable says
so first; a lost target next; damage next; then the capture (clean or with an obstacle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vgpa_cli.config import WorldConfig
from vgpa_cli.sim.state import WorldState

FAILURE_REASONS = ("timeout", "swallowed_obstacle", "damage", "dropped_target", "unstable")


@dataclass(frozen=True)
class Outcome:
    done: bool
    success: bool
    reason: str | None
    """None while running or on success; one of FAILURE_REASONS otherwise."""
    captured: bool
    """The capture condition (distance and tilt) holds now, whatever else is wrong."""

    @staticmethod
    def running(captured: bool = False) -> Outcome:
        # frozen, so one instance serves every step (building one cost ~2 µs)
        return _RUNNING[captured]

    @staticmethod
    def failed(reason: str, captured: bool = False) -> Outcome:
        assert reason in FAILURE_REASONS
        return Outcome(True, False, reason, captured)


_RUNNING = {False: Outcome(False, False, None, False), True: Outcome(False, False, None, True)}


def is_captured(distance: float, tilt_rad: float, cfg: WorldConfig) -> bool:
    """Eq. 9 and Eq. 10 together: the cup holds the target upright."""
    return distance <= cfg.task.capture_distance and abs(tilt_rad) <= math.radians(
        cfg.task.capture_tilt_deg)


def judge(s: WorldState, cfg: WorldConfig, *, nan: bool, max_contact: float,
          target_tension: float, obstacle_tension: float, target_stem_angle: float) -> Outcome:
    t = cfg.task
    rx, ry, rz = s.target.rest.tolist()
    box, vmax2 = t.escape_box, t.max_speed * t.max_speed
    if nan:
        return Outcome.failed("unstable")
    fruits = s.fruits
    for p in (s.ee, *(f.position for f in fruits)):
        x, y, z = p.tolist()
        # outside the escape box, or not finite (a NaN or an infinity fails `<=` too)
        if not (abs(x - rx) <= box and abs(y - ry) <= box and abs(z - rz) <= box):
            return Outcome.failed("unstable")
    for f in fruits:
        vx, vy, vz = f.velocity.tolist()
        if not vx * vx + vy * vy + vz * vz <= vmax2:  # also catches NaN
            return Outcome.failed("unstable")
    if target_tension > cfg.fruit.peduncle_break_force or target_stem_angle > math.radians(
            cfg.fruit.knock_off_angle_deg):
        return Outcome.failed("dropped_target")
    # a torn-off unripe fruit is crop damage, like a bruised one
    if max_contact > t.damage_force or obstacle_tension > cfg.fruit.peduncle_break_force:
        return Outcome.failed("damage")
    (tx, ty, tz), (ex, ey, ez) = s.target.position.tolist(), s.ee.tolist()
    dx, dy, dz = tx - ex, ty - ey, tz - ez
    distance = math.sqrt(dx * dx + dy * dy + dz * dz)
    captured = is_captured(distance, s.tilt, cfg)
    if captured:
        if any(o.in_cavity for o in s.obstacles):
            return Outcome.failed("swallowed_obstacle", captured=True)
        return Outcome(True, True, None, True)
    if s.step >= t.max_steps:
        return Outcome.failed("timeout")
    return Outcome.running()
