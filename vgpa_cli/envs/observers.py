"""Where the agent's fruit positions come from.

An `Observer` turns the world into perceived fruit centres. The robot always knows its own cup
pose; only the fruit go through the observer. `GroundTruth` reads the simulator (training on
state, tests). Perception plugs in further observers (noise model, camera) behind the same
two methods, so the env, the agents and the baselines never ask where the numbers came from.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.detection import Detector
from vgpa_cli.perception.detectors import make_detector
from vgpa_cli.perception.extrinsics import Calibration, calibrate
from vgpa_cli.perception.noise import NoiseModel
from vgpa_cli.perception.pipeline import (
    Cup,
    FramePerception,
    LocaliseConfig,
    in_cup,
    perceive_frame,
    track,
)
from vgpa_cli.perception.visibility import ray_visibility
from vgpa_cli.sim.camera import Frame
from vgpa_cli.sim.state import WorldState
from vgpa_cli.sim.world import World


@dataclass
class Perceived:
    target: np.ndarray
    """Estimated target centre (3,), world frame (m)."""
    obstacles: list[np.ndarray] = field(default_factory=list)
    """Estimated obstacle centres, in no promised order (a camera cannot name them)."""
    compute_time: float = 0.0
    """Wall-clock seconds spent perceiving (detection + localisation), for harvest time."""


class Observer(Protocol):
    name: str

    def reset(self, world: World, rng: np.random.Generator) -> None:
        """A new trial starts in `world`; draw any per-trial randomness from `rng`."""

    def perceive(self, world: World, state: WorldState) -> Perceived:
        """Fruit positions as this observer sees them now."""


class GroundTruth:
    """The simulator's own fruit positions."""

    name = "state"

    def reset(self, world: World, rng: np.random.Generator) -> None:
        pass

    def perceive(self, world: World, state: WorldState) -> Perceived:
        t0 = time.perf_counter()
        # the state's arrays are fresh every step, so no copies are needed
        out = Perceived(target=state.target.position,
                        obstacles=[o.position for o in state.obstacles])
        out.compute_time = time.perf_counter() - t0
        return out


def _cup(world: World, state: WorldState):
    """The cup as `ray_visibility` wants it: (ee, axis, outer radius, below, above)."""
    g = world.cfg.gripper
    return (state.ee, state.axis, g.outer_radius, g.height - g.ee_below_rim, g.ee_below_rim)


class NoisyState:
    """Ground truth plus perception-like error from the fitted noise model.

    Each fruit's error is drawn per call from its bin (the scenario's occlusion level × how
    much of it the camera would see now, by ray casting against the other fruit and the cup);
    a fruit the camera would miss is dropped, except the target, which keeps its last
    estimate (as `CameraObserver` does). All draws come from the rng given in `reset`, so one
    seed gives one noise sequence."""

    name = "noisy"

    def __init__(self, model: NoiseModel | None = None) -> None:
        self.model = model or NoiseModel.load()
        self.rng = np.random.default_rng(0)
        self.level = "moderate"
        self.eye = np.zeros(3)
        self.last_target: np.ndarray | None = None

    def reset(self, world: World, rng: np.random.Generator) -> None:
        self.rng = rng
        assert world.scenario is not None
        self.level = world.scenario.level
        self.eye = np.asarray(world.camera_pose().eye, dtype=float)
        self.last_target = None

    def perceive(self, world: World, state: WorldState) -> Perceived:
        t0 = time.perf_counter()
        fruits = state.fruits
        vis = ray_visibility(self.eye, [f.position for f in fruits], [f.radius for f in fruits],
                             _cup(world, state))
        seen: list[np.ndarray | None] = []
        for f, v in zip(fruits, vis):
            detected, offset = self.model.sample(self.rng, self.level, float(v))
            seen.append(f.position + offset if detected else None)
        target = seen[0]
        if target is None:
            target = self.last_target if self.last_target is not None else (
                fruits[0].position + self.model.sample(self.rng, self.level, 1.0)[1])
        self.last_target = target
        out = Perceived(target=target, obstacles=[p for p in seen[1:] if p is not None])
        out.compute_time = time.perf_counter() - t0
        return out


class CameraObserver:
    """The robot camera and the perception pipeline (the paper's Sec. III-A).

    Renders the camera every `every` control steps and in between keeps the last estimate.
    A target not detected keeps its last estimate (before the first sighting: the point the
    camera is aimed at, which is all the robot knows), moved where the cup's wall carried it
    when it is in the cup; an obstacle not detected is kept while it is in the cup or
    something nearer covers where it was (`pipeline.track`). `compute_time` counts detection
    and localisation only; rendering stands in for the camera's exposure and is timed apart
    in `render_time`.

    With the world's `perception.calibrate = "cup"` the first frame of a trial (and every
    `calibrate_every` steps) also calibrates the camera from the cup and the gutter
    (`perception.extrinsics`): every frame is then back-projected through the corrected view,
    or through the nominal one when the fit was poor (`calibration` says which and why). The
    fit's time is compute time."""

    name = "camera"

    def __init__(self, detector: Detector | str = "color", every: int = 1,
                 weights: str | None = None) -> None:
        if every < 1:
            raise VgpaError("the camera observer's `every` must be ≥ 1 control step")
        self._spec = detector
        self._weights = weights
        self.detector: Detector | None = None if isinstance(detector, str) else detector
        self.every = every
        self.steps = 0
        self.last: Perceived | None = None
        self.last_frame: FramePerception | None = None
        self.frame: Frame | None = None
        """The last rendered frame (for pictures and checks), as perceived: its `view` the
        one back-projected through (the corrected view when calibrated)."""
        self.render_time = 0.0
        self.calibration: Calibration | None = None
        """The trial's first calibration (None without `calibrate = "cup"`)."""
        self.view: tuple[float, ...] | None = None
        """The view every frame is back-projected through: the last good calibration's."""
        self.refits = self.refits_failed = 0
        self._cup: Cup | None = None
        """The cup at the last rendered frame (`pipeline.in_cup`)."""

    def reset(self, world: World, rng: np.random.Generator) -> None:
        if isinstance(self._spec, str) and self.detector is None:
            self.detector = make_detector(self._spec, world=world, weights=self._weights)
        self.steps = 0
        self.last = None
        self.last_frame = None
        self.frame = None
        self.render_time = 0.0
        self.calibration = None
        self.view = None
        self.refits = self.refits_failed = 0
        self._cup = None

    def perceive(self, world: World, state: WorldState) -> Perceived:
        if self.last is not None and self.steps % self.every != 0:
            self.steps += 1
            return Perceived(target=self.last.target, obstacles=list(self.last.obstacles))
        step = self.steps
        self.steps += 1
        assert self.detector is not None, "call reset() first"
        t0 = time.perf_counter()
        frame = world.render_camera()
        self.render_time += time.perf_counter() - t0
        spent = self._calibrate(world, frame, step)
        if self.view is not None:
            # the image is what it is; only the view it is back-projected through changes
            # (ground-truth measures keep projecting through the one that rendered it)
            frame = dataclasses.replace(frame, view=self.view, true_view=frame.render_view)
        self.frame = frame
        prev_target = None if self.last is None else self.last.target
        fp = perceive_frame(frame, self.detector, world.cfg.task, previous_target=prev_target)
        t1 = time.perf_counter()
        sizes = LocaliseConfig().radius
        cup = Cup.of(state.ee, state.axis, world.cfg.gripper)
        if fp.target is not None:
            target = fp.target.position
        elif prev_target is not None:  # unseen: where it was, or where the cup carried it
            carried = in_cup(prev_target, sizes["ripe"], cup, self._cup)
            target = prev_target if carried is None else carried
        else:
            target = np.asarray(world.camera_pose().target, dtype=float)
        previous = [] if self.last is None else self.last.obstacles
        obstacles = track(previous, [o.position for o in fp.obstacles], frame,
                          sizes["unripe"], cup=cup, cup_before=self._cup)
        self._cup = cup
        self.last_frame = fp
        self.last = Perceived(target=target, obstacles=obstacles,
                              compute_time=spent + fp.timings["total_s"]
                              + time.perf_counter() - t1)
        return self.last

    def _calibrate(self, world: World, frame: Frame, step: int) -> float:
        """Calibrate on this frame when the world asks for it now; the seconds it took."""
        p = world.cfg.perception
        if p.calibrate != "cup":
            return 0.0
        first = self.calibration is None
        if not first and not (p.calibrate_every and step % p.calibrate_every == 0):
            return 0.0
        cal = calibrate(frame, world.known_boxes(), step=world.step_count)
        if first:
            self.calibration = cal
        else:
            self.refits += 1
            self.refits_failed += not cal.ok
        if cal.ok:
            self.view = cal.view  # a refit that fails keeps the last good view
        return cal.seconds

    def calibration_record(self) -> dict | None:
        """What a trial stores of its calibration (None when it did not calibrate)."""
        if self.calibration is None:
            return None
        out = self.calibration.record()
        if self.refits:
            out |= {"refits": self.refits, "refits_failed": self.refits_failed}
        return out


OBSERVERS = ("state", "noisy", "camera")


def make_observer(kind: str, detector: str = "color", weights: str | None = None) -> Observer:
    """An observer by name: `state` (ground truth), `noisy` (ground truth + the fitted noise
    model), `camera` (render + perception pipeline with `detector`)."""
    if kind == "state":
        return GroundTruth()
    if kind == "noisy":
        return NoisyState()
    if kind == "camera":
        return CameraObserver(detector, weights=weights)
    raise VgpaError(f"unknown observer '{kind}' (choose from {', '.join(OBSERVERS)})")
