"""Typed configuration of the world and the task.

Every number of docs/design.md §2 lives here, once, with its unit. Other modules take a config
object; none of them holds a magic number of its own. Configs are frozen dataclasses so a
run's resolved config can be stored as JSON and rebuilt exactly (`to_dict` / `from_dict`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

from vgpa_cli.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class PhysicsConfig:
    time_step: float = 1.0 / 240.0
    """Physics step (s)."""
    substeps: int = 10
    """Physics steps per control step: control runs at 1 / (time_step * substeps) = 24 Hz."""
    gravity: float = -9.81
    """Gravity along z (m/s²)."""
    solver_iterations: int = 50
    """Bullet's constraint solver iterations per step."""


@dataclass(frozen=True)
class GutterConfig:
    underside_z: float = 1.00
    """Height of the gutter's underside, where peduncles attach (m)."""
    half_extents: tuple[float, float, float] = (0.40, 0.08, 0.03)
    """Half sizes of the gutter box along x, y, z (m)."""


@dataclass(frozen=True)
class FruitConfig:
    damping_ratio: float = 0.3
    """Damping ratio ζ of each fruit's pendulum; the hinge damping is set from it, so light and
    heavy fruit settle alike (ζ = 0.3 settles a 10 cm stem in about 1.5 s)."""
    hinge_mass: float = 0.001
    """Mass of the small link between the two hinges of the universal joint (kg)."""
    linear_damping: float = 0.3
    """Linear damping of the fruit link (air and leaf drag)."""
    angular_damping: float = 0.3
    """Angular damping of the fruit link."""
    lateral_friction: float = 0.6
    """Friction of the fruit skin against the cup and other fruit."""
    peduncle_break_force: float = 6.0
    """Peduncle tension or compression (N) above which the stem breaks or the fruit is
    knocked off: the target's loss is `dropped_target`."""
    buckle_force: float = 0.5
    """A peduncle pushed along its length from below buckles above this load (N): the fruit
    rises instead of being squeezed against a rigid stem."""
    buckle_travel: float = 1.0
    """A buckled peduncle shortens by at most this fraction of its length."""
    stand_hold: float = 1.5
    """A fruit on a stand (`FruitSpec.mount = "stand"`) is held by a dry friction in each
    hinge of this many times its largest gravity torque m·g·L: gravity cannot swing it back
    from any angle, and the cup moves it with a push of about this many times its weight."""
    knock_off_angle_deg: float = 100.0
    """A stem swung past this angle from hanging has folded over: the fruit is knocked off."""
    ripe_rgba: tuple[float, float, float, float] = (0.82, 0.08, 0.10, 1.0)
    """Colour of a ripe fruit."""
    stem_rgba: tuple[float, float, float, float] = (0.25, 0.45, 0.15, 1.0)
    """Colour of a peduncle (visual only: the stem has no collision shape)."""
    stem_radius: float = 0.0015
    """Visual radius of the peduncle (m)."""


@dataclass(frozen=True)
class GripperConfig:
    outer_radius: float = 0.030
    """Outer radius of the swallowing cup (m)."""
    cavity_radius: float = 0.024
    """Inner (cavity) radius of the cup (m)."""
    height: float = 0.070
    """Height of the cup from its bottom to its rim (m)."""
    ee_below_rim: float = 0.020
    """The end-effector point is the cavity centre this far below the rim (m)."""
    floor_thickness: float = 0.005
    """Thickness of the cup's floor (m)."""
    wall_pieces: int = 12
    """Number of convex box pieces making the cup wall (≥ 8)."""
    mass: float = 0.3
    """Mass of the cup (kg)."""
    max_force: float = 40.0
    """Bound on the force of the constraint that drives the cup in pose (N)."""
    lateral_friction: float = 0.5
    """Friction of the cup."""
    max_tilt_deg: float = 35.0
    """Commanded roll and pitch are clipped to ± this (deg)."""
    rgba: tuple[float, float, float, float] = (0.62, 0.64, 0.68, 1.0)
    """Colour of the cup."""


@dataclass(frozen=True)
class ActionConfig:
    max_translation: float = 0.010
    """An action of ±1 moves the commanded end-effector by this much per control step (m)."""
    max_rotation_deg: float = 3.0
    """An action of ±1 rotates the commanded roll or pitch by this much per step (deg)."""
    workspace_half_extent: float = 0.20
    """The commanded end-effector stays within ± this of the target's rest position in x
    and y (m)."""
    workspace_z: tuple[float, float] = (0.70, 1.05)
    """The commanded end-effector height stays in this range (m)."""


@dataclass(frozen=True)
class CameraConfig:
    width: int = 320
    """Image width (px)."""
    height: int = 240
    """Image height (px)."""
    fov_deg: float = 58.0
    """Vertical field of view (deg)."""
    near: float = 0.05
    """Near clipping plane (m), > 0."""
    far: float = 2.0
    """Far clipping plane (m)."""
    offset: tuple[float, float, float] = (0.0, -0.30, -0.06)
    """Camera eye relative to the target's rest position: in front (−y) and a little below,
    looking at the target (m)."""
    light_direction: tuple[float, float, float] = (0.3, -1.0, 1.0)
    """Direction of the renderer's light."""


@dataclass(frozen=True)
class TaskConfig:
    max_steps: int = 200
    """Control steps in one harvest trial before `timeout`."""
    start_jitter: float = 0.005
    """At every reset the cup starts up to ± this from the scenario's start pose, per axis,
    drawn from the env's seed (m): repeated trials of one scene differ as on a real robot."""
    capture_distance: float = 0.010
    """Eq. 9: the target is captured when ‖p_target − p_ee‖ ≤ this (m)."""
    capture_tilt_deg: float = 10.0
    """Eq. 10: the cup axis must be within this of vertical at capture (deg)."""
    damage_force: float = 10.0
    """A gripper contact force on any fruit above this is `damage` (N)."""
    push_band: tuple[float, float] = (0.040, 0.045)
    """Eq. 8: an obstacle is separated when its offset from the target lies in this band (m)."""
    stay_put: float = 0.010
    """The target counts as where it hung while within this of its rest position (m): every
    low-level goal carries the target's displacement, so reaching a sub-goal by knocking the
    target (a side approach, a push that lifts it) is a miss (`envs.rewards`). Clean
    captures were measured at ≤ 2.4 mm."""
    push_offset: str = "x"
    """What Eq. 8's band measures: `x` — |x_obstacle − x_target|, the paper's (obs-to-tar)_x
    (default); `lateral` — the handled obstacle's horizontal distance from the target's
    vertical axis (the ROI's own measure: the band begins at its edge). In this world x runs
    along the gutter, where the side neighbours hang, and the learned push moves obstacles
    along y, which only `lateral` rewards (docs/decisions/agent.md, issue 5)."""
    push_goal: str = "band"
    """The push's sub-goal, reward and termination: `band` — Eq. 8 as the paper writes it
    (the offset in `push_band`, measured by `push_offset`); `chain` — skill chaining: the
    grasp's initiation set, fitted to the hand-over states from which the tuned scripted
    swallow harvests (`envs.chaining`, `benchmarks/initiation_set.py`): the handled obstacle's
    lateral offset in `chain_offset`, the cup in the push's frame within `chain_along` and
    `chain_across`, and only obstacles nearer the axis than `chain_clear` count as in the
    way."""
    chain_offset: tuple[float, float] = (0.030, 0.060)
    """`chain`: the handled obstacle's horizontal distance from the target's axis at the
    hand-over (m). This and the next three are the fit of `benchmarks/initiation_set.py` on
    the training suite (docs/decisions/agent.md, issue 20)."""
    chain_along: tuple[float, float] = (-0.008, 0.016)
    """`chain`: the cup's offset from the target's axis towards the handled obstacle (m): the
    wall holds it out from about beneath the target."""
    chain_across: float = 0.010
    """`chain`: the cup's largest offset from the target's axis across that direction (m)."""
    chain_clear: float = 0.024
    """`chain`: an ROI obstacle this far or further from the target's axis is deflected by the
    rising wall (measured), so it is not in the grasp's way: the option schedule pushes only
    those nearer (m)."""
    roi_radius: float = 0.040
    """Radius of the region of interest around the target's vertical axis (m): an obstacle
    centre closer than this laterally is in the way of the rising cup."""
    roi_above: float = 0.015
    """The ROI reaches this far above the target centre (m)."""
    roi_below: float = 0.120
    """The ROI reaches this far below the target centre (m)."""
    reward_weights: tuple[float, float] = (0.7, 0.3)
    """Weights of the distance and pose rewards in the low-level reward."""
    escape_box: float = 0.5
    """A body more than this from the target's rest position (any axis) is `unstable` (m)."""
    max_speed: float = 5.0
    """A fruit faster than this is `unstable` (m/s)."""


CALIBRATIONS = ("none", "cup")


@dataclass(frozen=True)
class PerceptionConfig:
    calibrate: str = "none"
    """How the camera knows where it is: `none` — it back-projects through its nominal
    (calibrated-once) pose; `cup` — it calibrates itself at the start of every trial from
    the robot's own cup and the gutter, whose poses it knows (`perception.extrinsics`),
    and back-projects through the corrected pose (the nominal one, recorded why, when the
    fit is poor)."""
    calibrate_every: int = 0
    """With `cup`: calibrate again every this many control steps (0: at the trial's start
    only). A refit that fails keeps the last good pose."""

    def label(self) -> str:
        """What an evaluation records and Table I names: `none`, `cup`, `cup/every 50`."""
        if self.calibrate == "none" or not self.calibrate_every:
            return self.calibrate
        return f"{self.calibrate}/every {self.calibrate_every}"


@dataclass(frozen=True)
class WorldConfig:
    """Everything the simulated world needs; one object, stored with every run."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    gutter: GutterConfig = field(default_factory=GutterConfig)
    fruit: FruitConfig = field(default_factory=FruitConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)

    def __post_init__(self) -> None:
        g = self.gripper
        if not 0 < g.cavity_radius < g.outer_radius:
            raise ConfigError("gripper.cavity_radius must lie between 0 and gripper.outer_radius")
        if g.wall_pieces < 8:
            raise ConfigError("gripper.wall_pieces must be at least 8")
        if not 0 < self.camera.near < self.camera.far:
            raise ConfigError("camera.near must be > 0 and below camera.far")
        if self.physics.substeps < 1 or self.physics.time_step <= 0:
            raise ConfigError("physics.substeps must be ≥ 1 and physics.time_step > 0")
        lo, hi = self.task.push_band
        if not 0 <= lo < hi:
            raise ConfigError("task.push_band must be (low, high) with 0 ≤ low < high")
        if self.task.push_goal not in ("band", "chain"):
            raise ConfigError(f"task.push_goal must be 'band' or 'chain', "
                              f"not '{self.task.push_goal}'")
        lo, hi = self.task.chain_offset
        a_lo, a_hi = self.task.chain_along
        if not (0 <= lo < hi and a_lo < a_hi and self.task.chain_across > 0
                and self.task.chain_clear > 0):
            raise ConfigError("task.chain_offset and task.chain_along must be (low, high) with "
                              "low < high, chain_across and chain_clear > 0")
        if self.perception.calibrate not in CALIBRATIONS:
            raise ConfigError(f"perception.calibrate must be one of {', '.join(CALIBRATIONS)}, "
                              f"not '{self.perception.calibrate}'")
        if self.perception.calibrate_every < 0:
            raise ConfigError("perception.calibrate_every must be ≥ 0 (0: at a trial's start "
                              "only)")
        if self.task.push_offset not in ("lateral", "x"):
            raise ConfigError(f"task.push_offset must be 'lateral' or 'x', "
                              f"not '{self.task.push_offset}'")

    def with_calibration(self, calibrate: str | None) -> WorldConfig:
        """This world with the camera's self-calibration set (`perception.calibrate`; None
        keeps the world's own)."""
        if calibrate is None:
            return self
        return dataclasses.replace(
            self, perception=dataclasses.replace(self.perception, calibrate=calibrate))

    @property
    def control_dt(self) -> float:
        """Simulated seconds per control step."""
        return self.physics.time_step * self.physics.substeps

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> WorldConfig:
        return from_dict(cls, data or {})


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested table as dotted keys (`task.push_goal`); lists stay values."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    """`flatten`'s inverse."""
    out: dict[str, Any] = {}
    for k, v in flat.items():
        *parents, leaf = k.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = v
    return out


def from_dict(cls: type[T], data: dict[str, Any], path: str = "") -> T:
    """Build dataclass `cls` from a (partial) nested dict; unknown keys are an error.

    Missing keys keep their defaults, so a config file need only name what it changes.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"config {path or 'root'}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{path}.{key}" if path else key
        if key not in fields:
            raise ConfigError(f"config: unknown field '{where}'")
        default = getattr(cls(), key)  # type: ignore[call-arg]
        meta = fields[key].metadata
        if "part" in meta:  # an optional part: absent (None) or a table of its fields
            kwargs[key] = None if value is None else from_dict(meta["part"], value, where)
        elif default is None and "kind" in meta:  # an optional value
            if value is not None and not isinstance(value, meta["kind"]):
                raise ConfigError(f"config: '{where}' must be a "
                                  f"{meta['kind'].__name__}, got {value!r}")
            kwargs[key] = value
        elif dataclasses.is_dataclass(default):
            kwargs[key] = from_dict(type(default), value, where)
        elif isinstance(default, tuple) and "..." in str(fields[key].type):
            kwargs[key] = _coerce_variadic(value, default, where)
        else:
            kwargs[key] = _coerce(value, default, where)
    return cls(**kwargs)


def _coerce_variadic(value: Any, default: tuple, where: str) -> tuple:
    """A `tuple[T, ...]` field (hidden widths, say): any length ≥ 1, each item as the
    default's first."""
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"config: '{where}' must be a non-empty list")
    return tuple(_coerce(v, default[0], f"{where}[{i}]") for i, v in enumerate(value))


def _coerce(value: Any, default: Any, where: str) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config: '{where}' must be true or false, got {value!r}")
        return value
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config: '{where}' must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"config: '{where}' must be finite, got {value!r}")
        if isinstance(default, int) and not float(value).is_integer():
            raise ConfigError(f"config: '{where}' must be a whole number, got {value!r}")
        return type(default)(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise ConfigError(f"config: '{where}' must be a list of {len(default)} values")
        return tuple(_coerce(v, d, f"{where}[{i}]") for i, (v, d) in enumerate(zip(value, default)))
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"config: '{where}' must be a string, got {value!r}")
        return value
    return value
