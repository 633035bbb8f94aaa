"""`vgpa/StrawberryHarvest-v0`: one harvest trial on one scenario, as a goal-conditioned env.

- Observation: a `Dict` with `observation`, `achieved_goal`, `desired_goal` (HER's layout).
  The observation is target-centred: what the cup and the fruit look like from the (perceived)
  target, see `OBS_LAYOUT`.
- Action: 5-D end-effector deltas in [−1, 1] (Δx, Δy, Δz ×10 mm; Δroll, Δpitch ×3°).
- Reward: the low-level reward of Eqs. 8–10 for the current option, from `compute_reward`.
- The option (push or grasp) can be changed within a trial while the world persists
  (`set_option`), which is what the hierarchy drives; `reset(options={"option": ...})`
  chooses the first one (default `grasp`: the whole harvest as one goal; `auto`: the
  vision-guided option from ground truth at every step).
- terminated: the harvest trial ended (success or a failure); truncated: the 200-step limit.
- `info`: `is_success` (the current option's sub-goal reached), `harvest_success`,
  `failure_reason`, `option`, `sim_time`, `separated`, `scenario_id`. Wall-clock perception
  time is not in `info` (it would break step determinism): read `env.unwrapped.compute_time`.
- Ground truth for perception checks and the noise model: `env.unwrapped.world_state`.
- Domain shift (`shift=`, a name, a TOML file or a loaded `Shift`; `vgpa_cli.sim.shift`): each
  reset draws the trial's sample from the reset seed on the shift's own streams, never from
  `np_random`, so a (scene, seed, shift) triple is one world for every method and an
  unshifted trial is unchanged. The draw is `env.unwrapped.shift_sample`. Under the `state`
  observer only the physical shifts (fruit, stems) reach the policy; the sensor shifts
  (camera pose, depth noise, light) act on rendered frames, i.e. the `camera` observer.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vgpa_cli.config import WorldConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.chaining import initiation_test, push_frame
from vgpa_cli.envs.observers import GroundTruth, Observer, Perceived
from vgpa_cli.envs.vectors import axis_order, centres, floats, minus
from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.roi import (
    obstacles_in_roi,
    obstacles_in_way,
    vision_guided_option,
)
from vgpa_cli.policy.observation import MAX_OBSTACLES, OBS_DIM, OBS_LAYOUT
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.sim.outcome import Outcome
from vgpa_cli.sim.shift import Shift, ShiftSample, load_shift, shifted_trial
from vgpa_cli.sim.state import WorldState
from vgpa_cli.sim.world import World

HANDLED_TRACK = 0.030
"""The pushed obstacle is followed from frame to frame as the detection nearest its last
perceived place, within this (m); beyond it the last place is kept (the cup hides it)."""
SHIFT_RESEEDS = 0x5253  # the stream of shift seeds for unseeded resets


def default_scenarios() -> list[Scenario]:
    """The training suite: `scenarios/train` if it is here, else generated in memory (seed 0),
    so the env works on a fresh machine before `vgpa scenarios gen` has run."""
    from vgpa_cli.scenarios.generator import generate_suite
    from vgpa_cli.scenarios.io import load_suite

    here = Path("scenarios") / "train"
    if here.is_dir() and any(here.glob("*.json")):
        return load_suite(here)
    return generate_suite(0, "train", 100)


class StrawberryHarvestEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 24}

    def __init__(self, scenarios: Sequence[Scenario] | str | Path | None = None,
                 world_config: WorldConfig | dict | None = None,
                 observer: Observer | None = None, render_mode: str | None = None,
                 max_steps: int | None = None, shift: Shift | str | Path | None = None) -> None:
        super().__init__()
        if isinstance(world_config, dict) or world_config is None:
            world_config = WorldConfig.from_dict(world_config)
        self.cfg = world_config
        if scenarios is None:
            self.scenarios = default_scenarios()
        elif isinstance(scenarios, (str, Path)):
            from vgpa_cli.scenarios.io import load_suite
            self.scenarios = load_suite(scenarios)
        else:
            self.scenarios = list(scenarios)
        if not self.scenarios:
            raise VgpaError("the environment needs at least one scenario")
        self._by_id = {s.id: s for s in self.scenarios}
        self.observer: Observer = observer or GroundTruth()
        self.render_mode = render_mode
        self.max_steps = max_steps or self.cfg.task.max_steps
        self.world = World(self.cfg)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        # bounded: positions stay within the 0.5 m escape box, speeds below 5 m/s
        goal = spaces.Box(-10.0, 10.0, shape=(R.GOAL_DIM,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-10.0, 10.0, shape=(OBS_DIM,), dtype=np.float32),
            "achieved_goal": goal,
            "desired_goal": goal,
        })
        self.scenario: Scenario | None = None
        self.option = R.GRASP
        self.auto_option = False
        self.world_state: WorldState | None = None
        self.perceived: Perceived | None = None
        self.outcome: Outcome = Outcome.running()
        self._handled: int | None = None  # index into the world's obstacles (for rewards)
        self._handled_seen: np.ndarray | None = None  # where perception has it
        self._target0: np.ndarray | None = None  # the perceived target at the trial's start
        self._desired: tuple[Any, dict[int, np.ndarray]] = (None, {})  # `_desired_goal`'s
        self.compute_time = 0.0
        self.shift = load_shift(shift)
        self.shift_sample: ShiftSample | None = None
        """This trial's draw of `shift` (None without a shift)."""
        self._shift_seeds: np.random.Generator | None = None

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        self.scenario = self._pick_scenario(options.get("scenario"))
        snap: TrialSnapshot | None = options.get("snapshot")
        if snap is not None:  # a training curriculum's start: a world recorded mid-trial
            self.world.load(snap.scenario, fruit=snap.fruit)
            self.world_state = self.world.restore_bytes(snap.physics, snap.book)
        elif self.shift is None:  # `fruit`: a trial's own peduncles (an oracle's replica)
            self.world_state = self.world.load(self._jittered(self.scenario),
                                               fruit=options.get("fruit"))
        else:
            self.shift_sample = self.shift.sample(self._shift_seed(seed), self.cfg.camera)
            trial = shifted_trial(self.shift_sample, self.scenario, self.cfg)
            self.world_state = self.world.load(self._jittered(trial.scenario), fruit=trial.fruit,
                                               camera=trial.camera)
        self.observer.reset(self.world, self.np_random)
        self.outcome = Outcome.running()
        self.compute_time = 0.0
        self._perceive()
        self._target0 = (np.asarray(snap.target0, dtype=float).copy() if snap is not None
                         else np.asarray(self.perceived.target, dtype=float).copy())
        opt = options.get("option", "grasp")
        self.auto_option = opt == "auto"
        self.set_option(self._vg_truth() if self.auto_option else _option_index(opt))
        return self._obs(), self._info()

    def step(self, action):
        assert self.scenario is not None, "call reset() first"
        if self.outcome.done:
            raise RuntimeError("the trial has ended: call reset()")
        self.world_state = self.world.step(action)
        self._perceive()
        self._track_handled()
        if self.auto_option:
            vg = self._vg_truth()
            if vg != self.option:
                self.set_option(vg)
        self.outcome = self.world.outcome(self.world_state)
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}))
        truncated = bool(self.outcome.reason == "timeout" or
                         (self.world.step_count >= self.max_steps and not self.outcome.done))
        terminated = bool(self.outcome.done and not truncated)
        if truncated and not self.outcome.done:
            self.outcome = Outcome.failed("timeout")
        return obs, reward, terminated, truncated, self._info(reward)

    def compute_reward(self, achieved_goal, desired_goal, info):
        """Eqs. 8–10 from the goal vectors alone; batched (HER calls it on whole batches)."""
        return R.compute_reward(achieved_goal, desired_goal, self.cfg.task)

    def perceived_reached(self) -> bool:
        """The current option's sub-goal as the robot can test it: Eqs. 8–10 on the perceived
        achieved goal (`perceived_achieved`). An option ends on this at evaluation."""
        return float(self.compute_reward(self.perceived_achieved(), self._desired_goal(),
                                         {})) == 0.0

    def render(self):
        if self.render_mode == "rgb_array":
            return self.world.render_camera().rgb
        return None

    def close(self):
        self.world.close()

    # ------------------------------------------------------------------ hierarchy hooks
    def set_option(self, option: int | str) -> None:
        """Switch the current option within the trial; the world is left as it is. A push
        takes the obstacle in the grasp's way nearest the target's axis (as perceived:
        `obstacles_in_way`, the ROI's under `band`) as the one to move, or, with none in the
        way (a push π^H chose under the ROI initiation set), the ROI obstacle nearest the
        axis."""
        self.option = _option_index(option)
        self._handled = None
        self._handled_seen = None
        if self.option == R.PUSH and self.perceived is not None:
            p = self.perceived
            inside = (obstacles_in_way(p.target, p.obstacles, self.cfg.task)
                      or obstacles_in_roi(p.target, p.obstacles, self.cfg.task))
            if inside:
                seen = np.asarray(self.perceived.obstacles[inside[0]], dtype=float)
                self._handled_seen = seen.copy()
                self._handled = self._true_index(seen)

    def vision_guided_option(self) -> int:
        """Push if the perceived ROI holds an obstacle, grasp otherwise (paper Sec. III-B)."""
        assert self.perceived is not None
        return vision_guided_option(self.perceived.target, self.perceived.obstacles,
                                    self.cfg.task)

    def subgoals(self) -> tuple[bool, bool]:
        """(obstacles separated, target harvested) in the true world: the high level's g^h.
        Separated: no obstacle in the grasp's way (`obstacles_in_way`: the ROI's, under
        `band`)."""
        s = self.world_state
        assert s is not None
        target, obstacles = centres(s)
        separated = not obstacles_in_way(target, obstacles, self.cfg.task)
        return separated, bool(self.outcome.success)

    def in_initiation_set(self) -> bool:
        """Whether the running push has brought the true world into the grasp's initiation
        set (`envs.chaining.initiation_test` on its handled obstacle): measurement only, for
        the push bench and diagnosis — never an input of a policy."""
        s = self.world_state
        assert s is not None
        if self._handled is None:
            return False
        t = s.target.position
        handled = s.obstacles[self._handled].position
        others = [o.position - t for i, o in enumerate(s.obstacles) if i != self._handled]
        return initiation_test(handled - t, s.ee - t, t - s.target.rest, others, self.cfg.task)

    def high_level_achieved(self) -> np.ndarray:
        return R.high_level_achieved(*self.subgoals())

    def save_world(self):
        """Snapshot the world and the trial's bookkeeping (panda-gym's save_state): the option,
        the handled obstacle (true and as perceived), the outcome so far. Within one trial, on
        one client; an observer that remembers (the camera's) is not rewound."""
        seen = None if self._handled_seen is None else self._handled_seen.copy()
        return (self.world.save(), self.option, self._handled, seen, self.outcome,
                self.compute_time)

    def restore_world(self, snap) -> None:
        wsnap, self.option, self._handled, seen, self.outcome, self.compute_time = snap
        self._handled_seen = None if seen is None else seen.copy()
        self.world_state = self.world.restore(wsnap)
        self._perceive()

    # ------------------------------------------------------------------ internals
    def _pick_scenario(self, choice) -> Scenario:
        if choice is None:
            return self.scenarios[int(self.np_random.integers(len(self.scenarios)))]
        if isinstance(choice, Scenario):
            return choice
        if isinstance(choice, (int, np.integer)):
            return self.scenarios[int(choice) % len(self.scenarios)]
        if isinstance(choice, str):
            if choice not in self._by_id:
                raise VgpaError(f"unknown scenario id '{choice}'")
            return self._by_id[choice]
        raise VgpaError(f"options['scenario'] must be a Scenario, an index or an id, not {choice!r}")

    def _jittered(self, scenario: Scenario) -> Scenario:
        """The scenario with the cup's start moved by up to ±`task.start_jitter` per axis, drawn
        from `np_random`: a robot never starts twice from one pose, so a scene's repeated trials
        differ, while one (scene, seed) pair is the same world for every method."""
        j = self.cfg.task.start_jitter
        if j <= 0:
            return scenario
        gs = scenario.gripper_start
        offset = self.np_random.uniform(-j, j, 3)
        moved = tuple(float(v) for v in np.asarray(gs.position) + offset)
        return dataclasses.replace(scenario, gripper_start=dataclasses.replace(gs, position=moved))

    def _shift_seed(self, seed: int | None) -> int:
        """The trial's shift seed: the reset seed itself, so trial k of a scene meets the same
        shifted world whatever the method. An unseeded reset takes the next seed of a stream
        started at the last seeded one (from OS entropy before any), as `np_random` does."""
        if seed is not None:
            self._shift_seeds = np.random.default_rng(
                np.random.SeedSequence([seed, SHIFT_RESEEDS]))
            return int(seed)
        if self._shift_seeds is None:
            self._shift_seeds = np.random.default_rng()
        return int(self._shift_seeds.integers(2**63))

    def _perceive(self) -> None:
        assert self.world_state is not None
        self.perceived = self.observer.perceive(self.world, self.world_state)
        self.compute_time += self.perceived.compute_time

    def _vg_truth(self) -> int:
        s = self.world_state
        assert s is not None
        return vision_guided_option(*centres(s), self.cfg.task)

    def _true_index(self, point) -> int | None:
        s = self.world_state
        if s is None or not s.obstacles:
            return None
        d = [float(np.linalg.norm(o.position - np.asarray(point))) for o in s.obstacles]
        return int(np.argmin(d))

    def _track_handled(self) -> None:
        """Follow the pushed obstacle in perception: the detection nearest its last perceived
        place, if within `HANDLED_TRACK` (else it stays where it was last seen)."""
        if self._handled_seen is None or self.perceived is None or not self.perceived.obstacles:
            return
        d = [float(np.linalg.norm(np.asarray(p) - self._handled_seen))
             for p in self.perceived.obstacles]
        k = int(np.argmin(d))
        if d[k] <= HANDLED_TRACK:
            self._handled_seen = np.asarray(self.perceived.obstacles[k], dtype=float).copy()

    def current_observation(self) -> dict[str, np.ndarray]:
        """The observation of the world as it is now, for the current option (after a
        `set_option`, whose goal and flags change without a step)."""
        return self._obs()

    def _obs(self) -> dict[str, np.ndarray]:
        """The observation (`OBS_LAYOUT`), written as Python floats and made a float32 array
        once at the end: the same doubles rounded to float32 the same way as writing each
        slice into the array, without a NumPy call per slice."""
        s, p = self.world_state, self.perceived
        assert s is not None and p is not None and self._target0 is not None
        tx, ty, tz = np.asarray(p.target, dtype=float).tolist()
        ex, ey, ez = s.ee.tolist()
        x0, y0, z0 = self._target0.tolist()
        o = [0.0] * OBS_DIM
        o[OBS_LAYOUT["ee_minus_target"]] = (ex - tx, ey - ty, ez - tz)
        o[OBS_LAYOUT["roll_pitch"]] = (s.roll, s.pitch)
        o[OBS_LAYOUT["ee_velocity"]] = s.ee_velocity.tolist()
        o[OBS_LAYOUT["target_below_gutter"]] = (self.cfg.gutter.underside_z - tz,)
        o[OBS_LAYOUT["target_displacement"]] = (tx - x0, ty - y0, tz - z0)
        if self._handled_seen is not None:
            hx, hy, hz = self._handled_seen.tolist()
            o[OBS_LAYOUT["handled_minus_target"]] = (hx - tx, hy - ty, hz - tz)
            o[OBS_LAYOUT["handled_present"]] = (1.0,)
        rel = [[x - tx, y - ty, z - tz] for x, y, z in map(floats, p.obstacles)]
        base = OBS_LAYOUT["obstacles_minus_target"].start
        for k, j in enumerate(axis_order(rel)[:MAX_OBSTACLES]):
            o[base + 4 * k: base + 4 * k + 4] = (*rel[j], 1.0)
        o[OBS_LAYOUT["option"].start + self.option] = 1.0
        return {"observation": np.array(o, dtype=np.float32), "achieved_goal": self._achieved(),
                "desired_goal": self._desired_goal()}

    def _desired_goal(self) -> np.ndarray:
        """`R.desired_goal` of the current option, built once per option and task (a step
        needs it twice), handed out as a copy so no caller can change the kept one."""
        task = self.cfg.task
        if self._desired[0] is not task:
            self._desired = (task, {})
        goals = self._desired[1]
        if self.option not in goals:
            goals[self.option] = R.desired_goal(self.option, task)
        return goals[self.option].copy()

    def _push_fields(self, obstacle, target, ee) -> tuple[float, tuple[float, float]]:
        """A push's achieved fields: Eq. 8's measure of the obstacle's offset from the target
        (`task.push_offset`) under `band`; under `chain` its horizontal distance from the
        target's axis and the cup's (along, across) in the push's frame (`push_frame`). No
        obstacle handled: `NO_OBSTACLE`, never a reached push."""
        if obstacle is None:
            return R.NO_OBSTACLE, (0.0, 0.0)
        if self.cfg.task.push_goal == "chain":
            offset, along, across = push_frame(np.asarray(obstacle) - target,
                                               np.asarray(ee) - target)
            return offset, (along, across)
        dx = float(obstacle[0] - target[0])
        if self.cfg.task.push_offset == "lateral":
            return math.hypot(dx, float(obstacle[1] - target[1])), (0.0, 0.0)
        return abs(dx), (0.0, 0.0)

    def _achieved(self) -> np.ndarray:
        """The achieved goal from the true world: rewards (and HER, and the critic) judge
        what physically happened."""
        s = self.world_state
        assert s is not None
        t = s.target.position
        handled = None if self._handled is None else s.obstacles[self._handled].position
        offset, frame = self._push_fields(handled, t, s.ee)
        return R.achieved_goal(self.option, offset, minus(s.ee, t), s.tilt,
                               minus(t, s.target.rest), frame)

    def perceived_achieved(self) -> np.ndarray:
        """The achieved goal as the robot perceives it: the perceived target and pushed
        obstacle, the cup's own pose."""
        s, p = self.world_state, self.perceived
        assert s is not None and p is not None and self._target0 is not None
        t = np.asarray(p.target, dtype=float)
        offset, frame = self._push_fields(self._handled_seen, t, s.ee)
        return R.achieved_goal(self.option, offset, minus(s.ee, t), s.tilt,
                               minus(t, self._target0), frame)

    def snapshot(self) -> TrialSnapshot:
        """The world as it is now, for a training curriculum to start a later episode here
        (`reset(options={"snapshot": …})`)."""
        assert self._target0 is not None
        physics, book = self.world.save_bytes()
        return TrialSnapshot(physics=physics, book=book, scenario=self.world.scenario,
                             fruit=self.world.fruit_cfg, target0=self._target0.copy())

    def _info(self, reward: float | None = None) -> dict[str, Any]:
        separated, harvested = self.subgoals()
        return {
            "is_success": bool(reward is not None and reward == 0.0),
            "perceived_success": self.perceived_reached() if reward is not None else False,
            "harvest_success": harvested,
            "failure_reason": self.outcome.reason,
            "option": self.option,
            "separated": separated,
            "sim_time": self.world.sim_time,
            "scenario_id": self.scenario.id if self.scenario else None,
        }


@dataclass
class TrialSnapshot:
    """A world recorded mid-trial (`StrawberryHarvestEnv.snapshot`): the physics (a `.bullet`
    file's bytes), the world's bookkeeping, the trial's own (jittered, shifted) scenario and
    peduncles, and where perception first saw the target."""

    physics: bytes
    book: dict
    scenario: Scenario
    fruit: Any
    target0: np.ndarray


def _option_index(option: int | str) -> int:
    if isinstance(option, str):
        if option not in R.OPTION_NAMES:
            raise VgpaError(f"unknown option '{option}' (push or grasp)")
        return R.OPTION_NAMES.index(option)
    if int(option) not in (R.PUSH, R.GRASP):
        raise VgpaError(f"unknown option {option!r} (0 = push, 1 = grasp)")
    return int(option)
