"""The paper's rewards (Eqs. 7–10) and the goal vectors HER relabels.

Goal vector (`GOAL_DIM` = 10), achieved and desired alike:

    [o_push, o_grasp, push_offset, ee−target x, y, z, tilt, target displacement x, y, z]

- `o_push, o_grasp`: one-hot of the option the goal belongs to;
- `push_offset` (push only): the offset Eq. 8 measures of the obstacle being pushed from the
  target (`task.push_offset`: |x_obstacle − x_target|, or the horizontal distance from the
  target's axis; under `chain` always the horizontal distance); `NO_OBSTACLE` when nothing
  is handled — a push with nothing to push is no push. Desired: the middle of Eq. 8's band,
  so a ±half-band tolerance is exactly Eq. 8 (under `chain`: the middle of the chain box);
- `ee−target` (grasp): p_ee − p_target (desired 0: Eq. 9); (push, `task.push_goal =
  "chain"` only) the cup in the push's frame — along and across the direction from the
  target's axis to the handled obstacle, then 0 (`envs.chaining`); with `band` it is 0 for a
  push, as before;
- `tilt`: the cup's angle from vertical (Eq. 10; desired 0);
- `target displacement`: the target's centre minus where it hung at rest (desired 0). It is
  what the universal option framework does with the positions that must stay put: a sub-goal
  reached by knocking the hanging target — a side approach that swings it off, a push that
  lifts it — is a miss, for real and for HER's relabelled goals alike. The tolerance is
  `task.stay_put` (10 mm; clean captures measured ≤ 2.4 mm, docs/decisions/agent.md).

A field an option does not use is 0 in both its achieved and its desired goal, so relabelling
never carries it. `compute_reward` reads nothing but these vectors, batched, as HER needs.
"""

from __future__ import annotations

import math

import numpy as np

from vgpa_cli.config import TaskConfig
from vgpa_cli.envs.chaining import chain_desired, in_chain_box

# the goal vector's layout is the policy's contract; the rest of the code reads it as R.*
from vgpa_cli.policy.observation import (  # noqa: F401
    GOAL_DIM,
    GRASP,
    I_DELTA,
    I_DISP,
    I_OFFSET,
    I_OPTION,
    I_TILT,
    NO_OBSTACLE,
    OPTION_NAMES,
    PUSH,
)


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

    Push goals score |achieved offset − desired offset| ≤ half of Eq. 8's band (with the
    desired offset at the band's middle this is Eq. 8 itself); grasp goals score ‖Δ_achieved −
    Δ_desired‖ ≤ 10 mm (Eq. 9 when Δ_desired = 0). Both need the target where the goal wants
    it (‖displacement − desired‖ ≤ `task.stay_put`) and add the pose term of Eq. 10.
    """
    a = np.asarray(achieved, dtype=float)
    d = np.asarray(desired, dtype=float)
    if a.ndim == 1 and d.ndim == 1:
        return _reward_one(a.tolist(), d.tolist(), task)
    lo, hi = task.push_band
    is_push = d[..., PUSH] > 0.5
    if task.push_goal == "chain":
        r_push = in_chain_box(a[..., I_OFFSET], a[..., 3], a[..., 4],
                              (d[..., I_OFFSET], d[..., 3], d[..., 4]), task)
    else:
        r_push = np.abs(a[..., I_OFFSET] - d[..., I_OFFSET]) <= (hi - lo) / 2 + 1e-12
    r_grasp = np.linalg.norm(a[..., I_DELTA] - d[..., I_DELTA], axis=-1) <= (
        task.capture_distance + 1e-12)
    put = np.linalg.norm(a[..., I_DISP] - d[..., I_DISP], axis=-1) <= task.stay_put + 1e-12
    r_dist = np.where(np.where(is_push, r_push, r_grasp) & put, 0.0, -1.0)
    r_pose = pose_reward(a[..., I_TILT], task.capture_tilt_deg)
    return low_level_reward(r_dist, r_pose, task.reward_weights)


def _reward_one(a: list[float], d: list[float], task: TaskConfig) -> float:
    """`compute_reward` for one goal pair in plain floats (the env calls it every step; numpy's
    per-call overhead was 14 µs of a 250 µs step). Tested equal to the batched path."""
    lo, hi = task.push_band
    if d[PUSH] > 0.5 and task.push_goal == "chain":
        ok = bool(in_chain_box(a[I_OFFSET], a[3], a[4], (d[I_OFFSET], d[3], d[4]), task))
    elif d[PUSH] > 0.5:
        ok = abs(a[I_OFFSET] - d[I_OFFSET]) <= (hi - lo) / 2 + 1e-12
    else:
        ok = _norm3(a, d, 3) <= task.capture_distance + 1e-12
    ok = ok and _norm3(a, d, 7) <= task.stay_put + 1e-12
    upright = abs(a[I_TILT]) <= math.radians(task.capture_tilt_deg) + 1e-12
    w_dist, w_pose = task.reward_weights
    return w_dist * (0.0 if ok else -1.0) + w_pose * (0.0 if upright else -1.0)


def _norm3(a: list[float], d: list[float], i: int) -> float:
    x, y, z = a[i] - d[i], a[i + 1] - d[i + 1], a[i + 2] - d[i + 2]
    return math.sqrt(x * x + y * y + z * z)


# The goal vectors are built as lists and made float32 arrays once (the env builds three a
# step): each value is rounded to float32 exactly as writing it into the array would.


def desired_goal(option: int, task: TaskConfig) -> np.ndarray:
    g = [0.0] * GOAL_DIM
    g[option] = 1.0
    if option == PUSH and task.push_goal == "chain":
        g[I_OFFSET], g[3], g[4] = chain_desired(task)
    elif option == PUSH:
        g[I_OFFSET] = sum(task.push_band) / 2.0
    return np.array(g, dtype=np.float32)


def achieved_goal(option: int, push_offset: float, ee_to_target, tilt: float,
                  displacement=(0.0, 0.0, 0.0), cup_in_push_frame=(0.0, 0.0)) -> np.ndarray:
    """The achieved goal of `option`: the fields it does not use stay 0. `cup_in_push_frame`
    (along, across) is a `chain` push's; a `band` push leaves it 0."""
    g = [0.0] * GOAL_DIM
    g[option] = 1.0
    if option == PUSH:
        g[I_OFFSET] = push_offset
        g[3], g[4] = cup_in_push_frame
    else:
        g[I_DELTA] = _three(ee_to_target)
    g[I_TILT] = tilt
    g[I_DISP] = _three(displacement)
    return np.array(g, dtype=np.float32)


def _three(v) -> list:
    """A 3-vector's items (an array's as Python floats), checked for length as the array's
    slice assignment did."""
    out = v.tolist() if isinstance(v, np.ndarray) else list(v)
    if len(out) != 3:
        raise ValueError(f"expected 3 values, got {len(out)}")
    return out


def high_level_achieved(separated: bool, harvested: bool) -> np.ndarray:
    """g^h: the one-hot of the furthest sub-goal met — (0,1) harvested, (1,0) obstacles
    separated, zeros if neither."""
    if harvested:
        return np.array([0.0, 1.0], dtype=np.float32)
    if separated:
        return np.array([1.0, 0.0], dtype=np.float32)
    return np.zeros(2, dtype=np.float32)
