"""The strawberry-cluster world: gutter, fruit on peduncles, the cup, the camera.

`World` knows physics and the harvest outcome, nothing of RL. One control step applies a 5-D
end-effector action (Δx, Δy, Δz, Δroll, Δpitch in [−1, 1]) over `substeps` physics steps,
the commanded pose interpolated across them so the cup moves smoothly, and watches every
physics step for contact forces and peduncle loads. Fruit move by contact physics only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vgpa_cli.config import WorldConfig
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.sim.bullet import make_client
from vgpa_cli.sim.camera import CameraPose, Frame, camera_pose_for, render
from vgpa_cli.sim.fruit import (
    Fruit, build_fruit, fruit_position, fruit_velocity, stem_angle, stem_reaction,
)
from vgpa_cli.sim.gripper import (
    Gripper, build_gripper, cup_axis, drive, gripper_pose, in_cavity, tilt_from_roll_pitch,
)
from vgpa_cli.sim.outcome import FAILURE_REASONS, Outcome, judge

__all__ = ["World", "WorldState", "FruitState", "Outcome", "FAILURE_REASONS"]


@dataclass(frozen=True)
class FruitState:
    position: np.ndarray
    velocity: np.ndarray
    rest: np.ndarray
    radius: float
    is_target: bool
    in_cavity: bool


@dataclass(frozen=True)
class WorldState:
    """Ground truth after a control step: what the noise model and perception checks use."""

    ee: np.ndarray
    ee_velocity: np.ndarray
    axis: np.ndarray
    roll: float
    pitch: float
    tilt: float
    """Angle of the cup axis from vertical (rad), measured from the body."""
    target: FruitState
    obstacles: tuple[FruitState, ...]
    sim_time: float
    step: int

    @property
    def fruits(self) -> tuple[FruitState, ...]:
        return (self.target, *self.obstacles)


@dataclass
class _Monitor:
    """What a trial has felt so far, updated every physics step."""

    max_contact: dict[int, float] = field(default_factory=dict)
    max_tension: dict[int, float] = field(default_factory=dict)
    nan: bool = False


class World:
    """One PyBullet client holding one scenario at a time."""

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg or WorldConfig()
        self.client = make_client(self.cfg.physics)
        self.scenario: Scenario | None = None
        self.fruits: list[Fruit] = []
        self.gripper: Gripper | None = None
        self.gutter: int = -1
        self.step_count = 0
        self.monitor = _Monitor()
        self._fruit_uids: set[int] = set()

    # ------------------------------------------------------------------ building
    def load(self, scenario: Scenario) -> WorldState:
        """Rebuild the world for `scenario`, at rest, and return its state."""
        c = self.client
        c.resetSimulation()
        ph = self.cfg.physics
        c.setGravity(0.0, 0.0, ph.gravity)
        c.setPhysicsEngineParameter(fixedTimeStep=ph.time_step, numSubSteps=0,
                                    numSolverIterations=ph.solver_iterations,
                                    deterministicOverlappingPairs=1)
        g = self.cfg.gutter
        hx, hy, hz = g.half_extents
        tx, ty, _ = scenario.target.attach
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=[hx, hy, hz])
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=[hx, hy, hz],
                                  rgbaColor=[0.15, 0.15, 0.17, 1.0])
        self.gutter = c.createMultiBody(0.0, col, vis, [tx, ty, g.underside_z + hz])
        self.fruits = [build_fruit(c, scenario.target, self.cfg.fruit, True)]
        self.fruits += [build_fruit(c, o, self.cfg.fruit, False) for o in scenario.obstacles]
        self._fruit_uids = {f.uid for f in self.fruits}
        gs = scenario.gripper_start
        self.gripper = build_gripper(c, self.cfg.gripper, gs.position, gs.roll, gs.pitch)
        self.scenario = scenario
        self.step_count = 0
        self.monitor = _Monitor()
        return self.state()

    def close(self) -> None:
        try:
            self.client.disconnect()
        except Exception:  # already gone
            pass

    # ------------------------------------------------------------------ acting
    def step(self, action) -> WorldState:
        """Apply one 5-D action over one control step; returns the new state."""
        assert self.gripper is not None and self.scenario is not None, "load() a scenario first"
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=float).reshape(-1)[:5]), -1.0, 1.0)
        gr, ac = self.gripper, self.cfg.action
        start_p, start_r, start_q = gr.target_position.copy(), gr.target_roll, gr.target_pitch
        goal_p = self._clip_workspace(start_p + a[:3] * ac.max_translation)
        lim = math.radians(self.cfg.gripper.max_tilt_deg)
        dr = math.radians(ac.max_rotation_deg)
        goal_r = float(np.clip(start_r + a[3] * dr, -lim, lim))
        goal_q = float(np.clip(start_q + a[4] * dr, -lim, lim))
        n = self.cfg.physics.substeps
        for k in range(1, n + 1):
            f = k / n
            drive(self.client, gr, start_p + f * (goal_p - start_p),
                  start_r + f * (goal_r - start_r), start_q + f * (goal_q - start_q))
            self.client.stepSimulation()
            self._watch()
        gr.target_position, gr.target_roll, gr.target_pitch = goal_p, goal_r, goal_q
        self.step_count += 1
        return self.state()

    def settle(self, seconds: float) -> WorldState:
        """Let the world run with the cup held where it is commanded (no action)."""
        steps = int(round(seconds / self.cfg.control_dt))
        for _ in range(steps):
            for _ in range(self.cfg.physics.substeps):
                self.client.stepSimulation()
                self._watch()
        return self.state()

    def _clip_workspace(self, p: np.ndarray) -> np.ndarray:
        assert self.scenario is not None
        ac = self.cfg.action
        c = np.asarray(self.scenario.target.rest_position)
        lo = np.array([c[0] - ac.workspace_half_extent, c[1] - ac.workspace_half_extent,
                       ac.workspace_z[0]])
        hi = np.array([c[0] + ac.workspace_half_extent, c[1] + ac.workspace_half_extent,
                       ac.workspace_z[1]])
        return np.clip(p, lo, hi)

    def _watch(self) -> None:
        """Record contact forces on fruit and peduncle tension after one physics step."""
        c, m = self.client, self.monitor
        assert self.gripper is not None
        for cp in c.getContactPoints(bodyA=self.gripper.uid):
            uid, force = cp[2], cp[9]
            if uid in self._fruit_uids:
                if not math.isfinite(force):
                    m.nan = True
                    continue
                m.max_contact[uid] = max(m.max_contact.get(uid, 0.0), force)
        for fr in self.fruits:
            t = self._tension(fr)
            if not math.isfinite(t):
                m.nan = True
            elif t > m.max_tension.get(fr.uid, 0.0):
                m.max_tension[fr.uid] = t

    def _tension(self, fruit: Fruit) -> float:
        """Pull along the peduncle (N): what would snap it. The hinge reports its reaction in
        the fruit link's frame, whose z runs up the stem (at rest it reads +m·g). Compression
        is not counted: a real stem buckles under it, and a squeezed fruit shows up as
        contact force instead."""
        return float(stem_reaction(self.client, fruit)[2])

    # ------------------------------------------------------------------ observing
    def state(self) -> WorldState:
        assert self.gripper is not None
        c = self.client
        ee, orn = gripper_pose(c, self.gripper)
        vel = np.asarray(c.getBaseVelocity(self.gripper.uid)[0], dtype=float)
        axis = cup_axis(c, orn)
        roll, pitch, _ = c.getEulerFromQuaternion(orn)
        tilt = math.acos(max(-1.0, min(1.0, float(axis[2]))))
        states = []
        for fr in self.fruits:
            p = fruit_position(c, fr)
            states.append(FruitState(
                position=p, velocity=fruit_velocity(c, fr),
                rest=np.asarray(fr.spec.rest_position, dtype=float), radius=fr.radius,
                is_target=fr.is_target, in_cavity=in_cavity(self.cfg.gripper, ee, axis, p),
            ))
        return WorldState(ee=ee, ee_velocity=vel, axis=axis, roll=float(roll),
                          pitch=float(pitch), tilt=tilt, target=states[0],
                          obstacles=tuple(states[1:]), sim_time=self.sim_time,
                          step=self.step_count)

    @property
    def sim_time(self) -> float:
        return self.step_count * self.cfg.control_dt

    def outcome(self, state: WorldState | None = None) -> Outcome:
        """Judge the trial so far (DESIGN §2): success, a failure reason, or still running."""
        s = state or self.state()
        m = self.monitor
        target_uid = self.fruits[0].uid
        contact = max(m.max_contact.values(), default=0.0)
        target_tension = m.max_tension.get(target_uid, 0.0)
        obstacle_tension = max((v for k, v in m.max_tension.items() if k != target_uid),
                               default=0.0)
        assert self.scenario is not None
        angle = stem_angle(s.target.position, self.scenario.target.attach)
        return judge(s, self.cfg, nan=m.nan, max_contact=contact,
                     target_tension=target_tension, obstacle_tension=obstacle_tension,
                     target_stem_angle=angle)

    def commanded_tilt(self) -> float:
        assert self.gripper is not None
        return tilt_from_roll_pitch(self.gripper.target_roll, self.gripper.target_pitch)

    # ------------------------------------------------------------------ saving
    def save(self) -> tuple[int, dict]:
        """Snapshot physics and the trial's bookkeeping, so two policies can start alike."""
        assert self.gripper is not None
        sid = self.client.saveState()
        book = {
            "step": self.step_count,
            "monitor": _Monitor(dict(self.monitor.max_contact), dict(self.monitor.max_tension),
                                self.monitor.nan),
            "cmd": (self.gripper.target_position.copy(), self.gripper.target_roll,
                    self.gripper.target_pitch),
        }
        return sid, book

    def restore(self, snapshot: tuple[int, dict]) -> WorldState:
        assert self.gripper is not None
        sid, book = snapshot
        self.client.restoreState(stateId=sid)
        self.step_count = book["step"]
        m = book["monitor"]
        self.monitor = _Monitor(dict(m.max_contact), dict(m.max_tension), m.nan)
        p, r, q = book["cmd"]
        self.gripper.target_position, self.gripper.target_roll, self.gripper.target_pitch = (
            p.copy(), r, q)
        drive(self.client, self.gripper, p, r, q)
        return self.state()

    # ------------------------------------------------------------------ seeing
    def camera_pose(self) -> CameraPose:
        assert self.scenario is not None
        return camera_pose_for(self.cfg.camera, self.scenario.target.rest_position)

    def render_camera(self, pose: CameraPose | None = None, **light) -> Frame:
        """The robot camera's RGB-D frame (and the simulator's segmentation mask)."""
        return render(self.client, self.cfg.camera, pose or self.camera_pose(), **light)

    def render_side(self) -> Frame:
        """A view from the +x side, for pictures: shows heights and the cup's path."""
        assert self.scenario is not None
        t = np.asarray(self.scenario.target.rest_position)
        pose = CameraPose(eye=tuple(t + np.array([0.32, 0.0, -0.05])),
                          target=tuple(t + np.array([0.0, 0.0, -0.04])))
        return render(self.client, self.cfg.camera, pose)

    def fruit_uid_labels(self) -> dict[int, str]:
        """Body uid → 'ripe' / 'unripe', for the segmentation-mask detector."""
        return {f.uid: ("ripe" if f.is_target else "unripe") for f in self.fruits}
