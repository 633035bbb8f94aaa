"""The region of interest around the target: where the cup rises to swallow it.

The ROI is a vertical cylinder about the target's axis, `roi_radius` wide, from `roi_above`
above the target centre down to `roi_below` under it. An obstacle whose centre lies inside is
in the cup's way, so the vision-guided option is `push`; with none inside it is `grasp`.
These functions are pure geometry, shared by ground truth and by the camera pipeline.
"""

from __future__ import annotations

import numpy as np

from vgpa_cli.config import TaskConfig

PUSH, GRASP = 0, 1


def in_roi(target, point, task: TaskConfig) -> bool:
    """Is `point` (an obstacle centre) inside the ROI of a target at `target`?"""
    t = np.asarray(target, dtype=float)
    p = np.asarray(point, dtype=float)
    lateral = float(np.hypot(p[0] - t[0], p[1] - t[1]))
    dz = float(p[2] - t[2])
    return lateral < task.roi_radius and -task.roi_below <= dz <= task.roi_above


def obstacles_in_roi(target, obstacles, task: TaskConfig) -> list[int]:
    """Indices of the obstacle centres inside the ROI, nearest to the target's axis first."""
    t = np.asarray(target, dtype=float)
    inside = [i for i, o in enumerate(obstacles) if in_roi(t, o, task)]
    return sorted(inside, key=lambda i: float(np.hypot(*(np.asarray(obstacles[i])[:2] - t[:2]))))


def vision_guided_option(target, obstacles, task: TaskConfig) -> int:
    """The vision-guided option of the paper's Sec. III-B: push while anything is in the ROI."""
    return PUSH if obstacles_in_roi(target, obstacles, task) else GRASP
