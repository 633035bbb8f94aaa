"""The paper's rewards (Eqs. 7–10) and the goal vectors HER relabels.

Goal vector (`GOAL_DIM` = 7), achieved and desired alike:

    [o_push, o_grasp, push_offset, ee−target x, y, z, tilt]

- `o_push, o_grasp`: one-hot of the option the goal belongs to;
- `push_offset`: the offset of the obstacle being pushed from the target (achieved: its
  horizontal distance from the target's axis, or |x_obstacle − x_target| with
  `task.push_offset = "x"`) or the wanted offset (desired: the middle of Eq. 8's band, so a
  ±half-band tolerance is exactly Eq. 8);
- `ee−target`: p_ee − p_target (achieved) or its wanted value (desired: 0, Eq. 9);
- `tilt`: the cup's angle from vertical (achieved; Eq. 10 needs it; desired keeps 0).

`compute_reward` reads nothing but these vectors, batched, as HER needs.
"""

from __future__ import annotations

import math

import numpy as np

from vgpa_cli.config import TaskConfig

GOAL_DIM = 7
PUSH, GRASP = 0, 1
OPTION_NAMES = ("push", "grasp")
I_OPTION = slice(0, 2)
I_OFFSET = 2
I_DELTA = slice(3, 6)
I_TILT = 6


def push_reward(obstacle_to_target_x, band=(0.040, 0.045)):
    """Eq. 8: r_p = 0 if 0.04 ≤ |(obs − tar)_x| ≤ 0.045 else −1 (vectorised)."""
    d = np.abs(np.asarray(obstacle_to_target_x, dtype=float))
    return np.where((d >= band[0] - 1e-12) & (d <= band[1] + 1e-12), 0.0, -1.0)


def grasp_reward(ee_to_target, threshold=0.01):
    """Eq. 9: r_g = 0 if ‖p_ee − p_target‖ ≤ 0.01 m else −1 (vectorised over the last axis)."""
    d = np.linalg.norm(np.asarray(ee_to_target, dtype=float), axis=-1)
    return np.where(d <= threshold + 1e-12, 0.0, -1.0)


def pose_reward(theta, limit_deg=10.0):
    """Eq. 10: r_pose = 0 if |θ| ≤ 10° else −1, θ the cup's tilt from vertical in rad."""
    return np.where(np.abs(np.asarray(theta, dtype=float)) <= math.radians(limit_deg) + 1e-12,
                    0.0, -1.0)


def low_level_reward(r_dist, r_pose, weights=(0.7, 0.3)):
    """r = 0.7·r_dist + 0.3·r_pose (Sec. III-D)."""
    return weights[0] * np.asarray(r_dist, dtype=float) + weights[1] * np.asarray(r_pose,
                                                                                   dtype=float)


def high_level_reward(desired, achieved):
    """Eq. 7: r^H = 0 if g^H = g^h (element-wise) else −1 (vectorised over the last axis)."""
    eq = np.all(np.isclose(np.asarray(desired, float), np.asarray(achieved, float)), axis=-1)
    return np.where(eq, 0.0, -1.0)


def compute_reward(achieved, desired, task: TaskConfig):
    """The low-level reward from goal vectors alone (batched over leading axes).

    Push goals score |achieved offset − desired offset| ≤ half of Eq. 8's band (with the desired
    offset at the band's middle this is Eq. 8 itself); grasp goals score ‖Δ_achieved −
    Δ_desired‖ ≤ 10 mm (Eq. 9 when Δ_desired = 0). Both add the pose term of Eq. 10.
    """
    a = np.asarray(achieved, dtype=float)
    d = np.asarray(desired, dtype=float)
    if a.ndim == 1 and d.ndim == 1:
        return _reward_one(a.tolist(), d.tolist(), task)
    lo, hi = task.push_band
    is_push = d[..., PUSH] > 0.5
    r_push = np.where(np.abs(a[..., I_OFFSET] - d[..., I_OFFSET]) <= (hi - lo) / 2 + 1e-12,
                      0.0, -1.0)
    r_grasp = grasp_reward(a[..., I_DELTA] - d[..., I_DELTA], task.capture_distance)
    r_dist = np.where(is_push, r_push, r_grasp)
    r_pose = pose_reward(a[..., I_TILT], task.capture_tilt_deg)
    return low_level_reward(r_dist, r_pose, task.reward_weights)


def _reward_one(a: list[float], d: list[float], task: TaskConfig) -> float:
    """`compute_reward` for one goal pair in plain floats (the env calls it every step; numpy's
    per-call overhead was 14 µs of a 250 µs step). Tested equal to the batched path."""
    lo, hi = task.push_band
    if d[PUSH] > 0.5:
        ok = abs(a[I_OFFSET] - d[I_OFFSET]) <= (hi - lo) / 2 + 1e-12
    else:
        ex, ey, ez = a[3] - d[3], a[4] - d[4], a[5] - d[5]
        ok = math.sqrt(ex * ex + ey * ey + ez * ez) <= task.capture_distance + 1e-12
    upright = abs(a[I_TILT]) <= math.radians(task.capture_tilt_deg) + 1e-12
    w_dist, w_pose = task.reward_weights
    return w_dist * (0.0 if ok else -1.0) + w_pose * (0.0 if upright else -1.0)


def desired_goal(option: int, task: TaskConfig) -> np.ndarray:
    g = np.zeros(GOAL_DIM, dtype=np.float32)
    g[option] = 1.0
    if option == PUSH:
        g[I_OFFSET] = sum(task.push_band) / 2.0
    return g


def achieved_goal(option: int, push_offset: float, ee_to_target, tilt: float) -> np.ndarray:
    g = np.zeros(GOAL_DIM, dtype=np.float32)
    g[option] = 1.0
    g[I_OFFSET] = push_offset
    g[I_DELTA] = ee_to_target
    g[I_TILT] = tilt
    return g


def high_level_achieved(separated: bool, harvested: bool) -> np.ndarray:
    """g^h: the one-hot of the furthest sub-goal met — (0,1) harvested, (1,0) obstacles
    separated, zeros if neither."""
    if harvested:
        return np.array([0.0, 1.0], dtype=np.float32)
    if separated:
        return np.array([1.0, 0.0], dtype=np.float32)
    return np.zeros(2, dtype=np.float32)
