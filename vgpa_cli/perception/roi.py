"""The region of interest around the target: where the cup rises to swallow it.

The ROI is a vertical cylinder about the target's axis, `roi_radius` wide, from `roi_above`
above the target centre down to `roi_below` under it. An obstacle whose centre lies inside is
in the cup's way, so the vision-guided option is `push`; with none inside it is `grasp`.
These functions are pure geometry, shared by ground truth and by the camera pipeline.
"""

from __future__ import annotations

import math

from vgpa_cli.config import TaskConfig

PUSH, GRASP = 0, 1


def in_roi(target, point, task: TaskConfig) -> bool:
    """Is `point` (an obstacle centre) inside the ROI of a target at `target`?"""
    dx, dy = float(point[0]) - float(target[0]), float(point[1]) - float(target[1])
    dz = float(point[2]) - float(target[2])
    return dx * dx + dy * dy < task.roi_radius ** 2 and -task.roi_below <= dz <= task.roi_above


def lateral_distance(target, point) -> float:
    """Horizontal distance of `point` from the target's vertical axis (m)."""
    return math.hypot(float(point[0]) - float(target[0]), float(point[1]) - float(target[1]))


def obstacles_in_roi(target, obstacles, task: TaskConfig) -> list[int]:
    """Indices of the obstacle centres inside the ROI, nearest to the target's axis first."""
    inside = [i for i, o in enumerate(obstacles) if in_roi(target, o, task)]
    return sorted(inside, key=lambda i: lateral_distance(target, obstacles[i]))


def obstacles_in_way(target, obstacles, task: TaskConfig) -> list[int]:
    """The ROI obstacles a push must move before the grasp, nearest the axis first: every one
    under `task.push_goal = "band"` (the paper's rule); under `chain` only those nearer the
    target's axis than `task.chain_clear` — the rising wall deflects the others (measured),
    so they are outside the grasp's way (`envs.chaining`)."""
    inside = obstacles_in_roi(target, obstacles, task)
    if task.push_goal != "chain":
        return inside
    return [i for i in inside if lateral_distance(target, obstacles[i]) < way_radius(task)]


def way_radius(task: TaskConfig) -> float:
    """How near the target's axis (horizontally, strictly) an ROI obstacle must be to lie in
    the grasp's way (`obstacles_in_way`): the ROI's radius under `band`, `task.chain_clear`
    within it under `chain`."""
    if task.push_goal != "chain":
        return task.roi_radius
    return min(task.roi_radius, task.chain_clear)


def vision_guided_option(target, obstacles, task: TaskConfig) -> int:
    """The vision-guided option of the paper's Sec. III-B: push while anything is in the ROI
    (under `chain`: in the grasp's way, `obstacles_in_way`)."""
    return PUSH if obstacles_in_way(target, obstacles, task) else GRASP


LEVELS = ("none", "slight", "moderate", "dense")


def occlusion_level(target, obstacles, task: TaskConfig) -> str:
    """An estimate of the paper's occlusion level (Sec. IV-B) from obstacle centres.

    Only obstacles in the ROI count. One beneath the target (more than 45° below its
    horizontal) or at a side: `slight`; one beneath plus one at a side, or two: `moderate`;
    obstacles at both sides (along the gutter, x) with one beneath, or three and more:
    `dense`; none: `none`."""
    near = [(float(obstacles[i][0]) - float(target[0]), float(obstacles[i][1]) - float(target[1]),
             float(obstacles[i][2]) - float(target[2]))
            for i in obstacles_in_roi(target, obstacles, task)]
    if not near:
        return "none"
    beneath = [d for d in near if -d[2] > math.hypot(d[0], d[1])]
    sides = {d[0] > 0 for d in near if -d[2] <= math.hypot(d[0], d[1])}
    if len(near) >= 3 or (beneath and len(sides) == 2):
        return "dense"
    if len(near) == 2:
        return "moderate"
    return "slight"
