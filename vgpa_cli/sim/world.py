"""The strawberry-cluster world: gutter, fruit on peduncles, the cup, the camera.

`World` knows physics and the harvest outcome, nothing of RL. One control step applies a 5-D
end-effector action (Δx, Δy, Δz, Δroll, Δpitch in [−1, 1]) over `substeps` physics steps,
the commanded pose interpolated across them so the cup moves smoothly, and watches every
physics step for contact forces and peduncle loads. Fruit move by contact physics only.
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from vgpa_cli.config import FruitConfig, WorldConfig
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.sim.bullet import make_client
from vgpa_cli.sim.camera import CameraPose, CameraShift, Frame, camera_pose_for, render
from vgpa_cli.sim.fruit import FRUIT_LINK, Fruit, build_fruit, stem_angle
from vgpa_cli.sim.gripper import Gripper, build_gripper, cup_boxes, drive, in_cavity
from vgpa_cli.sim.monitor import Monitor, Watch
from vgpa_cli.sim.outcome import Outcome, judge
from vgpa_cli.sim.state import FruitState, WorldState

__all__ = ["World", "KnownBox"]

_Monitor = Monitor
"""The monitor's old name: a checkpoint's curriculum pickles world snapshots whose bookkeeping
holds one, and those written before the watch moved to `sim.monitor` name it so."""


@dataclass(frozen=True)
class KnownBox:
    """A box of the world whose pose the robot knows without looking: a piece of its own cup
    (the arm's kinematics) or the gutter (fixed structure, where it was built)."""

    centre: np.ndarray
    """(3,), world frame (m)."""
    rotation: np.ndarray
    """3×3: the box's axes in the world, as columns."""
    half_extents: np.ndarray
    """(3,), along the box's own axes (m)."""
    part: str
    """`cup` or `gutter`."""


class World:
    """One PyBullet client holding one scenario at a time."""

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg or WorldConfig()
        self.client = make_client(self.cfg.physics)
        self.scenario: Scenario | None = None
        self.fruit_cfg: FruitConfig = self.cfg.fruit
        """The peduncles of the loaded trial: `cfg.fruit`, or a domain shift's override."""
        self.camera_shift: CameraShift | None = None
        """The loaded trial's sensor shift (knocked camera, light, depth noise), if any."""
        self.fruits: list[Fruit] = []
        self.gripper: Gripper | None = None
        self.gutter: int = -1
        self.step_count = 0
        self.monitor = Monitor()
        self._watch: Watch | None = None
        self._restores = 0
        self._tilt_limit = math.radians(self.cfg.gripper.max_tilt_deg)
        self._rot_step = math.radians(self.cfg.action.max_rotation_deg)

    # ------------------------------------------------------------------ building
    def load(self, scenario: Scenario, *, fruit: FruitConfig | None = None,
             camera: CameraShift | None = None) -> WorldState:
        """Rebuild the world for `scenario`, at rest, and return its state.

        A domain shift (`vgpa_cli.sim.shift`) overrides, for this trial only, the peduncles'
        `fruit` config (hinge damping, buckle force) and the robot camera (`camera`); the
        fruit sizes, masses and stem lengths it changes come in `scenario` itself."""
        c = self.client
        self.fruit_cfg = fruit or self.cfg.fruit
        self.camera_shift = camera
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
        self.fruits = [build_fruit(c, scenario.target, self.fruit_cfg, True)]
        self.fruits += [build_fruit(c, o, self.fruit_cfg, False) for o in scenario.obstacles]
        gs = scenario.gripper_start
        self.gripper = build_gripper(c, self.cfg.gripper, gs.position, gs.roll, gs.pitch)
        self.scenario = scenario
        self.step_count = 0
        self.monitor = Monitor()
        self._rests = [np.asarray(f.spec.rest_position, dtype=float) for f in self.fruits]
        self._gripper_uid = self.gripper.uid
        self._watch = Watch(c, self._gripper_uid, [f.uid for f in self.fruits])
        # bound once: `state` reads every fruit link every control step
        self._fruit_link = functools.partial(c.getLinkState, linkIndex=FRUIT_LINK,
                                             computeLinkVelocity=1)
        ac = self.cfg.action
        r = np.asarray(scenario.target.rest_position)
        self._ws_lo = np.array([r[0] - ac.workspace_half_extent, r[1] - ac.workspace_half_extent,
                                ac.workspace_z[0]])
        self._ws_hi = np.array([r[0] + ac.workspace_half_extent, r[1] + ac.workspace_half_extent,
                                ac.workspace_z[1]])
        self._ws_bounds = (self._ws_lo.tolist(), self._ws_hi.tolist())
        return self.state()

    def close(self) -> None:
        try:
            self.client.disconnect()
        except Exception:  # already gone
            pass

    # ------------------------------------------------------------------ acting
    def step(self, action) -> WorldState:
        """Apply one 5-D action over one control step; returns the new state.

        The commanded pose is a handful of numbers, worked in plain floats: NumPy on
        3-vectors cost more in call overhead than the arithmetic. Each is the same IEEE
        operation, in the same order, as the array code it replaced (`min(max(p, lo), hi)`
        is `np.minimum(np.maximum(p, lo), hi)`), so every double comes out the same."""
        assert self.gripper is not None and self.scenario is not None, "load() a scenario first"
        a = [min(1.0, max(-1.0, v)) if math.isfinite(v) else 0.0
             for v in np.asarray(action, dtype=float).reshape(-1)[:5].tolist()]
        gr, ac = self.gripper, self.cfg.action
        p0, start_r, start_q = gr.target_position.tolist(), gr.target_roll, gr.target_pitch
        mt = ac.max_translation
        lo, hi = self._ws_bounds
        goal = [min(max(p0[i] + a[i] * mt, lo[i]), hi[i]) for i in range(3)]
        lim = self._tilt_limit
        dr = self._rot_step
        goal_r = min(lim, max(-lim, start_r + a[3] * dr))
        goal_q = min(lim, max(-lim, start_q + a[4] * dr))
        c = self.client
        n = self.cfg.physics.substeps
        cid, force = gr.constraint, gr.cfg.max_force
        rotating = goal_r != start_r or goal_q != start_q
        quaternion = c.getQuaternionFromEuler
        orn = quaternion([goal_r, goal_q, 0.0])
        dx, dy, dz = goal[0] - p0[0], goal[1] - p0[1], goal[2] - p0[2]
        x0, y0, z0 = p0
        step_sim, change = c.stepSimulation, c.changeConstraint
        watch, m = self._watch, self.monitor
        watching = watch.near()
        read = None
        for k in range(1, n + 1):
            f = k / n
            if rotating:
                orn = quaternion(
                    [start_r + f * (goal_r - start_r), start_q + f * (goal_q - start_q), 0.0])
            change(cid, [x0 + f * dx, y0 + f * dy, z0 + f * dz], orn, maxForce=force)
            step_sim()
            if watching:
                read = watch.physics_step(m)
        if watching:
            watch.stems(m, read)
        gr.target_position, gr.target_roll, gr.target_pitch = np.array(goal), goal_r, goal_q
        self.step_count += 1
        return self.state()

    def settle(self, seconds: float) -> WorldState:
        """Let the world run with the cup held where it is commanded (no action)."""
        steps = int(round(seconds / self.cfg.control_dt))
        for _ in range(steps):
            for _ in range(self.cfg.physics.substeps):
                self.client.stepSimulation()
                self._watch.physics_step(self.monitor)
        return self.state()

    # ------------------------------------------------------------------ observing
    def state(self) -> WorldState:
        """The world now, from one query of the cup and one per fruit link. The cup's axis
        and the in-cavity tests work on the tuples PyBullet returns; only the vectors a
        `WorldState` hands out become arrays."""
        assert self.gripper is not None
        c = self.client
        ee_t, orn = c.getBasePositionAndOrientation(self._gripper_uid)
        vel = c.getBaseVelocity(self._gripper_uid)[0]
        r = c.getMatrixFromQuaternion(orn)
        axis = (r[2], r[5], r[8])  # the body's z in the world: the cup's axis
        roll, pitch, _ = c.getEulerFromQuaternion(orn)
        tilt = math.acos(max(-1.0, min(1.0, axis[2])))
        gcfg = self.cfg.gripper
        link = self._fruit_link
        states = []
        for fr, rest in zip(self.fruits, self._rests):
            ls = link(fr.uid)
            # position, velocity, rest, radius, is_target, in_cavity (positional: ~2× faster)
            states.append(FruitState(np.array(ls[0]), np.array(ls[6]), rest, fr.radius,
                                     fr.is_target, in_cavity(gcfg, ee_t, axis, ls[0])))
        return WorldState(ee=np.array(ee_t), ee_velocity=np.array(vel), axis=np.array(axis),
                          roll=roll, pitch=pitch, tilt=tilt, target=states[0],
                          obstacles=tuple(states[1:]), sim_time=self.sim_time,
                          step=self.step_count)

    @property
    def sim_time(self) -> float:
        return self.step_count * self.cfg.control_dt

    def outcome(self, state: WorldState | None = None) -> Outcome:
        """Judge the trial so far (docs/design.md §2): success, a failure reason, or still
        running."""
        s = state or self.state()
        m = self.monitor
        target_uid = self.fruits[0].uid
        contact = max(m.max_contact.values(), default=0.0)
        target_tension = m.max_tension.get(target_uid, 0.0)
        obstacle_tension = max((v for k, v in m.max_tension.items() if k != target_uid),
                               default=0.0)
        assert self.scenario is not None
        angle = stem_angle(s.target.position.tolist(), self.scenario.target.attach)
        return judge(s, self.cfg, nan=m.nan, max_contact=contact,
                     target_tension=target_tension, obstacle_tension=obstacle_tension,
                     target_stem_angle=angle)

    # ------------------------------------------------------------------ saving
    def save(self) -> tuple[int, dict]:
        """Snapshot physics and the trial's bookkeeping, so two policies can start alike."""
        return self.client.saveState(), self._book()

    def restore(self, snapshot: tuple[int, dict]) -> WorldState:
        sid, book = snapshot
        self.client.restoreState(stateId=sid)
        return self._rebook(book)

    def save_bytes(self) -> tuple[bytes, dict]:
        """Snapshot physics as the bytes of a `.bullet` file, with the trial's bookkeeping.
        PyBullet's in-memory states do not survive the `resetSimulation` of the next `load`;
        a file's content restores into the same scenario loaded again."""
        fd, path = tempfile.mkstemp(prefix="vgpa-save-", suffix=".bullet")
        os.close(fd)
        try:
            self.client.saveBullet(path)
            with open(path, "rb") as f:
                data = f.read()
        finally:
            os.unlink(path)
        return data, self._book()

    def restore_bytes(self, physics: bytes, book: dict) -> WorldState:
        """Put back a `save_bytes` snapshot into this world, freshly loaded with the same
        scenario. PyBullet caches a restored file by its name (a second file of the same name
        restores the first one's content: measured), so every restore reads a file under a
        name of its own."""
        self._restores += 1
        fd, path = tempfile.mkstemp(prefix=f"vgpa-restore-{self._restores}-", suffix=".bullet")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(physics)
            self.client.restoreState(fileName=path)
        finally:
            os.unlink(path)
        return self._rebook(book)

    def _book(self) -> dict:
        assert self.gripper is not None
        return {
            "step": self.step_count,
            "monitor": self.monitor.copy(),
            "cmd": (self.gripper.target_position.copy(), self.gripper.target_roll,
                    self.gripper.target_pitch),
        }

    def _rebook(self, book: dict) -> WorldState:
        assert self.gripper is not None
        self.step_count = book["step"]
        self.monitor = book["monitor"].copy()
        p, r, q = book["cmd"]
        self.gripper.target_position, self.gripper.target_roll, self.gripper.target_pitch = (
            p.copy(), r, q)
        drive(self.client, self.gripper, p, r, q)
        return self.state()

    # ------------------------------------------------------------------ seeing
    def camera_pose(self) -> CameraPose:
        """The robot camera's calibrated pose: where the robot believes its camera is."""
        assert self.scenario is not None
        return camera_pose_for(self.cfg.camera, self.scenario.target.rest_position)

    def render_camera(self, pose: CameraPose | None = None, **light) -> Frame:
        """The robot camera's RGB-D frame (and the simulator's segmentation mask).

        Under the trial's camera shift the frame comes from the knocked camera, lit and with
        depth noise as the shift says, and keeps the calibrated view as `Frame.view`. An
        explicit `pose` (pictures, datasets) renders exactly that pose, unshifted."""
        if pose is None and self.camera_shift is not None:
            return self.camera_shift.render(self.client, self.cfg.camera, self.camera_pose(),
                                            self.step_count)
        return render(self.client, self.cfg.camera, pose or self.camera_pose(), **light)

    def render_side(self) -> Frame:
        """A view from the +x side, for pictures: shows heights and the cup's path."""
        assert self.scenario is not None
        t = np.asarray(self.scenario.target.rest_position)
        pose = CameraPose(eye=tuple(t + np.array([0.32, 0.0, -0.05])),
                          target=tuple(t + np.array([0.0, 0.0, -0.04])))
        return render(self.client, self.cfg.camera, pose)

    def known_boxes(self) -> list[KnownBox]:
        """The cup's pieces at its current pose (what the arm's kinematics report) and the
        gutter: the geometry the camera can calibrate itself against."""
        assert self.gripper is not None
        c = self.client
        out = []
        pos, orn = c.getBasePositionAndOrientation(self._gripper_uid)
        rot = np.asarray(c.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        for half, centre, yaw in cup_boxes(self.cfg.gripper):
            cy, sy = math.cos(yaw), math.sin(yaw)
            local = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
            out.append(KnownBox(np.asarray(pos) + rot @ np.asarray(centre), rot @ local,
                                np.asarray(half, dtype=float), "cup"))
        pos, orn = c.getBasePositionAndOrientation(self.gutter)
        rot = np.asarray(c.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        out.append(KnownBox(np.asarray(pos, dtype=float), rot,
                            np.asarray(self.cfg.gutter.half_extents, dtype=float), "gutter"))
        return out

    def fruit_uid_labels(self) -> dict[int, str]:
        """Body uid → 'ripe' / 'unripe', for the segmentation-mask detector."""
        return {f.uid: ("ripe" if f.is_target else "unripe") for f in self.fruits}
