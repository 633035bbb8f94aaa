"""The policy's input/output contract: what a robot feeds the networks, and what it gets.

One statement, read by the simulator's env (which builds observations to it), the learners,
the export (`interface.json` is written from it) and a robot's runtime:

- the observation vector (`OBS_LAYOUT`, `OBS_DIM`): target-centred, every slot perceived or
  the robot's own cup — the cup's pose and velocity, the perceived target's place, the
  perceived obstacles (nearest the target's axis first), the obstacle being pushed as
  perception tracks it, and the option being run;
- the goal vector (`GOAL_DIM` and its slices, `envs.rewards` computes it): which option, the
  push's offset, the cup relative to the target, its tilt, the target's displacement;
- the fixed input scales the networks see (`scale_obs`), the high level's state
  (`high_level_obs`) and its two goals (`HARVEST_GOAL`, `SEPARATE_GOAL`);
- the options' initiation sets read off an observation alone (`available_options`).

It imports no simulator and no learner: only numpy and the ROI's pure geometry.
"""

from __future__ import annotations

import numpy as np

from vgpa_cli.perception.roi import obstacles_in_roi, obstacles_in_way

# ---------------------------------------------------------------------------- options
PUSH, GRASP = 0, 1
OPTION_NAMES = ("push", "grasp")

# ---------------------------------------------------------------------------- observation
MAX_OBSTACLES = 4
OBS_LAYOUT = {
    "ee_minus_target": slice(0, 3),
    "roll_pitch": slice(3, 5),
    "ee_velocity": slice(5, 8),
    "target_below_gutter": slice(8, 9),
    "target_displacement": slice(9, 12),
    "handled_minus_target": slice(12, 15),
    "handled_present": slice(15, 16),
    "obstacles_minus_target": slice(16, 16 + 4 * MAX_OBSTACLES),  # (dx, dy, dz, present) × 4
    "option": slice(16 + 4 * MAX_OBSTACLES, 18 + 4 * MAX_OBSTACLES),
}
"""Everything in the observation is perceived, or the robot's own cup: the perceived target's
place (`target_displacement`: from where perception first saw it this trial), the perceived
obstacles, the obstacle being pushed as perception tracks it."""
OBS_DIM = 18 + 4 * MAX_OBSTACLES

# ---------------------------------------------------------------------------- goal
GOAL_DIM = 10
I_OPTION = slice(0, 2)
I_OFFSET = 2
I_DELTA = slice(3, 6)
I_TILT = 6
I_DISP = slice(7, 10)
NO_OBSTACLE = -1.0
"""The push offset when no obstacle is handled: never inside Eq. 8's band."""

HARVEST_GOAL = np.array([0.0, 1.0], dtype=np.float32)
"""g^H = (0, 1): the target harvested (what evaluation asks)."""
SEPARATE_GOAL = np.array([1.0, 0.0], dtype=np.float32)
"""g^H = (1, 0): the obstacles separated."""


# ---------------------------------------------------------------------------- the networks' view
def _obs_scale() -> np.ndarray:
    s = np.ones(OBS_DIM, dtype=np.float32)
    for key in ("ee_minus_target", "handled_minus_target", "target_displacement"):
        s[OBS_LAYOUT[key]] = 20.0
    s[OBS_LAYOUT["target_below_gutter"]] = 10.0
    s[OBS_LAYOUT["roll_pitch"]] = 2.0
    s[OBS_LAYOUT["ee_velocity"]] = 4.0
    base = OBS_LAYOUT["obstacles_minus_target"].start
    for k in range((OBS_LAYOUT["obstacles_minus_target"].stop - base) // 4):
        s[base + 4 * k: base + 4 * k + 3] = 20.0
    return s


#: Fixed input scales for the networks. The env speaks metres and radians, so the few
#: centimetres that matter here would reach the networks as ~0.01; ×20 puts 5 cm at 1.
#: Fixed (not running statistics) so training, resume and evaluation see identical inputs.
OBS_SCALE = _obs_scale()
GOAL_SCALE = np.array([1.0, 1.0, 20.0, 20.0, 20.0, 20.0, 2.0, 20.0, 20.0, 20.0],
                      dtype=np.float32)


def scale_obs(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The env's observation as the networks see it (any leading axes)."""
    return {"observation": (np.asarray(obs["observation"]) * OBS_SCALE).astype(np.float32),
            "achieved_goal": (np.asarray(obs["achieved_goal"]) * GOAL_SCALE).astype(np.float32),
            "desired_goal": (np.asarray(obs["desired_goal"]) * GOAL_SCALE).astype(np.float32)}


def unscale_goal(goal) -> np.ndarray:
    return np.asarray(goal, dtype=np.float64) / GOAL_SCALE


def unscale_obs(observation) -> np.ndarray:
    """A scaled observation vector (`scale_obs`) back in env units."""
    return np.asarray(observation, dtype=np.float64) / OBS_SCALE


#: the high level's state: the observation without the option flag and the handled obstacle
#: (both belong to the option being run, not to the scene)
HIGH_LEVEL_SLICES = (slice(0, OBS_LAYOUT["handled_minus_target"].start),
                     OBS_LAYOUT["obstacles_minus_target"])
HIGH_OBS_DIM = sum(s.stop - s.start for s in HIGH_LEVEL_SLICES)


def high_level_obs(observation: np.ndarray) -> np.ndarray:
    """The high level's state from a low-level observation vector (last axis)."""
    return np.concatenate([observation[..., s] for s in HIGH_LEVEL_SLICES], axis=-1)


# ---------------------------------------------------------------------------- initiation sets
def observed_obstacles(observation: np.ndarray) -> list[np.ndarray]:
    """The present obstacle slots of an observation vector (env units): each obstacle's
    centre minus the target's, nearest the target's axis first (as the env wrote them)."""
    o = np.asarray(observation, dtype=float)
    base = OBS_LAYOUT["obstacles_minus_target"].start
    return [o[base + 4 * k: base + 4 * k + 3] for k in range(MAX_OBSTACLES)
            if o[base + 4 * k + 3] > 0.5]


def available_options(observation: np.ndarray, task, push_open: str = "way") -> np.ndarray:
    """The options whose initiation set holds this state, as a (push, grasp) 0/1 vector read
    off the observation alone: the push needs a perceived obstacle in the grasp's way
    (`push_open = "way"`, `obstacles_in_way` on the obstacle slots: inside the ROI under
    `band`, nearer the axis than `task.chain_clear` under `chain`) or anywhere in the ROI
    (`"roi"`, the paper's choice) — a push with nothing to push is no option — and the grasp
    is always open (the settings `high.initiation_sets`, `high.push_initiation`)."""
    near = obstacles_in_way if push_open == "way" else obstacles_in_roi
    push = bool(near(np.zeros(3), observed_obstacles(observation), task))
    return np.array([float(push), 1.0], dtype=np.float32)
