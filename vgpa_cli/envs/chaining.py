"""Skill chaining: the push's sub-goal is the grasp's initiation set (docs/design.md §5).

A pushed fruit is a damped pendulum: it springs back when released, so Eq. 8's band tested
at one instant is crossed, not held. The tuned scripted push hands over beyond it, its wall
holding the fruit out while the swallow rises. Under `task.push_goal = "chain"` the push
ends where the swallow succeeds (Konidaris & Barto 2009: each option's goal region is the
next option's initiation set), on quantities a robot perceives:

- the handled obstacle's **offset**: its horizontal distance from the target's axis, in
  `task.chain_offset`;
- the cup in the **push's frame**: `along` the direction from the target's axis to the
  obstacle (the wall holds it out from just past the axis), in `task.chain_along`, and
  `across` it, within ±`task.chain_across`;
- the target where it hung (`task.stay_put`) and the cup upright (Eq. 10), as every sub-goal.

The thresholds were fitted to hand-over states sampled from the scripted push family, each
followed by the scripted swallow (`evaluation.initiation`, `benchmarks/initiation_set.py`;
docs/decisions/agent.md has the fit). They are a box around a desired point in the goal vector
(`envs.rewards`), so the reward stays sparse and HER's relabelled goals are judged by the
same test. Other obstacles: the rising wall deflects an obstacle `task.chain_clear` or more
off the axis (measured), so under `chain` only nearer ones are in the grasp's way and the
option schedule pushes only those (`perception.roi.obstacles_in_way`).

`band` keeps the paper's Eq. 8; everything here is then unused.
"""

from __future__ import annotations

import math

import numpy as np

from vgpa_cli.config import TaskConfig


def push_frame(obstacle_rel, ee_rel) -> tuple[float, float, float]:
    """(offset, along, across) of a handled obstacle and the cup, both relative to the target
    (m): the obstacle's horizontal distance from the target's axis, and the cup's horizontal
    offset from that axis along and across the direction to the obstacle."""
    ox, oy = float(obstacle_rel[0]), float(obstacle_rel[1])
    offset = math.hypot(ox, oy)
    if offset < 1e-9:
        ux, uy = 1.0, 0.0
    else:
        ux, uy = ox / offset, oy / offset
    cx, cy = float(ee_rel[0]), float(ee_rel[1])
    return offset, cx * ux + cy * uy, -cx * uy + cy * ux


def chain_desired(task: TaskConfig) -> tuple[float, float, float]:
    """The middle of the chain box: (offset, along, across)."""
    return 0.5 * sum(task.chain_offset), 0.5 * sum(task.chain_along), 0.0


def chain_tolerance(task: TaskConfig) -> tuple[float, float, float]:
    """The box's half-widths about `chain_desired`."""
    lo, hi = task.chain_offset
    a_lo, a_hi = task.chain_along
    return 0.5 * (hi - lo), 0.5 * (a_hi - a_lo), task.chain_across


def in_chain_box(offset, along, across, desired, task: TaskConfig):
    """The push's chain sub-goal on (offset, along, across) against a desired point (the box's
    middle, or a relabelled achieved point): vectorised, bounds inclusive."""
    t_off, t_al, t_ac = chain_tolerance(task)
    eps = 1e-12
    return ((np.abs(np.asarray(offset) - desired[0]) <= t_off + eps)
            & (np.abs(np.asarray(along) - desired[1]) <= t_al + eps)
            & (np.abs(np.asarray(across) - desired[2]) <= t_ac + eps))


def initiation_test(handled_rel, ee_rel, displacement, others_rel, task: TaskConfig) -> bool:
    """The grasp's initiation set after a push, fitted (module doc): the handled obstacle and
    the cup in the chain box, the target within `task.stay_put` of where it hung, and no
    other obstacle in the ROI's height band nearer the target's axis than `task.chain_clear`.
    All positions relative to the target (m); the same test whatever `task.push_goal` a push
    was trained for, so `band` and `chain` pushes are judged alike."""
    if handled_rel is None:
        return False
    offset, along, across = push_frame(handled_rel, ee_rel)
    if not bool(in_chain_box(offset, along, across, chain_desired(task), task)):
        return False
    if float(np.linalg.norm(displacement)) > task.stay_put + 1e-12:
        return False
    for q in others_rel:
        if -task.roi_below <= float(q[2]) <= task.roi_above and \
                math.hypot(float(q[0]), float(q[1])) < task.chain_clear:
            return False
    return True
