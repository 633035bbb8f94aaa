"""The camera pipeline of the paper's Sec. III-A: frame → detections → 3-D fruit → ROI.

`perceive_frame` runs one frame: detect, back-project each detection's visible surface
through the inverse of the camera's projection·view matrices, estimate each fruit centre from
that surface (sphere fit, or the nearest visible point pushed back along its ray by the fruit
radius), merge pieces of one fruit split by an occluder, pick the target (the ripe fruit),
and reason about occlusion: the obstacles in the ROI, the vision-guided option and an
occlusion level. `track` carries estimates across frames for an observer: a target that is
not seen keeps its last estimate, an obstacle that is not seen is kept while something
nearer (the rising cup, another fruit) stands where it was, and a fruit last seen inside
the cup's cavity is in the cup (`in_cup`): the robot knows where its cup is, and the wall
carries what the cup swallowed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from vgpa_cli.config import TaskConfig
from vgpa_cli.perception.detection import Detection, Detector
from vgpa_cli.perception.geometry import (
    camera_eye, focal_px, gl_matrix, metric_depth, pixels_to_world, pushed_back_centre,
    spheres_from_surface, world_to_pixels,
)
from vgpa_cli.perception.roi import GRASP, PUSH, obstacles_in_roi, occlusion_level
from vgpa_cli.sim.camera import NO_RETURN, Frame


@dataclass(frozen=True)
class LocaliseConfig:
    """Fruit sizes the localiser may assume (from the scenario generator's ranges)."""

    radius: dict[str, float] = field(default_factory=lambda: {"ripe": 0.0155, "unripe": 0.011})
    """Typical radius per class (m): the push-back distance when no sphere can be fitted."""
    radius_range: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "ripe": (0.010, 0.022), "unripe": (0.006, 0.017)})
    """A fitted radius outside this range (m) is not trusted."""
    merge_fraction: float = 0.7
    """Two same-class estimates closer than this × (r₁ + r₂) are one fruit split by an
    occluder (distinct fruit are at least r₁ + r₂ apart)."""
    box_depth_band: float = 1.2
    """For a box-only detection: surface pixels lie within this × radius behind the box's
    nearest depth around its centre."""


@dataclass(eq=False)  # identity, not array comparison
class FruitEstimate:
    position: np.ndarray
    """Estimated centre (3,), world frame (m)."""
    radius: float
    label: str
    score: float
    box: tuple[int, int, int, int]
    n_pixels: int
    rows: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))
    cols: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))


@dataclass
class FramePerception:
    target: FruitEstimate | None
    """The ripe fruit, or None when none is seen."""
    obstacles: list[FruitEstimate]
    """Unripe fruit seen in this frame."""
    roi_obstacles: list[int]
    """Indices into `obstacles` inside the target's ROI, nearest to its axis first."""
    option: int | None
    """The vision-guided option (PUSH / GRASP); None without a target."""
    occlusion_level: str
    """`none`, `slight`, `moderate` or `dense` from the obstacles seen around the target."""
    target_visible_fraction: float
    """Visible share of the target's silhouette, from its pixels and its estimated size."""
    timings: dict[str, float]
    """`detect_s`, `localise_s`, `total_s`: wall-clock seconds (rendering not included)."""


def surface_pixels(det: Detection, depth: np.ndarray, radius: float, near: float, far: float,
                   band: float) -> tuple[np.ndarray, np.ndarray]:
    """The visible-surface pixels of a detection: its own, or (box-only) the box's pixels
    within `band`·radius behind the nearest depth found around the box centre."""
    if det.rows is not None:
        return det.rows, det.cols
    sub = metric_depth(depth[det.y0:det.y1, det.x0:det.x1], near, far)
    h, w = sub.shape
    core = sub[h // 4: max(h // 4 + 1, 3 * h // 4), w // 4: max(w // 4 + 1, 3 * w // 4)]
    z0 = float(core.min())
    rr, cc = np.nonzero((sub >= z0 - 0.002) & (sub <= z0 + band * radius))
    return rr + det.y0, cc + det.x0


def localise(det: Detection, frame: Frame, cfg: LocaliseConfig, eye: np.ndarray
             ) -> list[FruitEstimate]:
    """The 3-D centres of one detection from its visible surface: usually one fruit, more
    when fruit of one colour overlap in the image and the detector joined them."""
    r0 = cfg.radius[det.label]
    rows, cols = surface_pixels(det, frame.depth, r0, frame.near, frame.far, cfg.box_depth_band)
    d = frame.depth[rows, cols]
    seen = d < NO_RETURN  # a real sensor's pixels with no depth return carry no surface point
    if not seen.all():
        rows, cols, d = rows[seen], cols[seen], d[seen]
    if len(rows) == 0:
        return []
    pts = pixels_to_world(rows, cols, d, frame.view, frame.projection, frame.width, frame.height)
    fits = spheres_from_surface(pts, cfg.radius_range[det.label])
    if not fits:  # too small or too odd a patch for a sphere: push the nearest point back
        return [_estimate(det, pushed_back_centre(pts, eye, r0), r0, rows, cols)]
    return [_estimate(det, c, r, rows[m], cols[m]) for c, r, m in fits]


def _estimate(det: Detection, centre: np.ndarray, radius: float, rows: np.ndarray,
              cols: np.ndarray) -> FruitEstimate:
    box = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
    return FruitEstimate(centre, radius, det.label, det.score, box, len(rows), rows, cols)


def _merge(estimates: list[FruitEstimate], frame: Frame, cfg: LocaliseConfig,
           eye: np.ndarray) -> list[FruitEstimate]:
    """Join same-class pieces of one fruit (split by a stem or a fruit in front) and refit."""
    out = list(estimates)
    merged = True
    while merged:
        merged = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                if a.label != b.label:
                    continue
                if np.linalg.norm(a.position - b.position) < cfg.merge_fraction * (a.radius + b.radius):
                    rows = np.r_[a.rows, b.rows]
                    cols = np.r_[a.cols, b.cols]
                    box = (min(a.box[0], b.box[0]), min(a.box[1], b.box[1]),
                           max(a.box[2], b.box[2]), max(a.box[3], b.box[3]))
                    det = Detection(*box, label=a.label, score=max(a.score, b.score),
                                    rows=rows, cols=cols)
                    joined = localise(det, frame, cfg, eye)
                    if len(joined) == 1:
                        out[i] = joined[0]
                        del out[j]
                        merged = True
                        break
            if merged:
                break
    return out


def visible_fraction(est: FruitEstimate, frame: Frame) -> float:
    """Pixels seen / pixels of the silhouette a sphere of the estimated size would cover."""
    rows, cols, _ = world_to_pixels(est.position, frame.view, frame.projection, frame.width,
                                    frame.height)
    eye = camera_eye(frame.view)
    dist = float(np.linalg.norm(est.position - eye))
    r_px = focal_px(frame.projection, frame.height) * est.radius / max(dist, 1e-6)
    return float(min(1.0, est.n_pixels / max(np.pi * r_px * r_px, 1.0)))


def perceive_frame(frame: Frame, detector: Detector, task_cfg: TaskConfig,
                   previous_target: np.ndarray | None = None,
                   cfg: LocaliseConfig | None = None) -> FramePerception:
    """Detect, localise and reason about occlusion in one frame (rendering excluded)."""
    cfg = cfg or LocaliseConfig()
    t0 = time.perf_counter()
    dets = detector.detect(frame)
    t1 = time.perf_counter()
    eye = camera_eye(frame.view)
    ests = [e for d in dets for e in localise(d, frame, cfg, eye)]
    ests = _merge(ests, frame, cfg, eye)
    ripe = [e for e in ests if e.label == "ripe"]
    target = None
    if ripe:
        if previous_target is not None:  # the fruit we were after, not a newly seen one
            target = min(ripe, key=lambda e: float(np.linalg.norm(e.position - previous_target)))
        else:
            target = max(ripe, key=lambda e: e.n_pixels)
    obstacles = [e for e in ests if e.label == "unripe"]
    if target is not None:
        pos = [o.position for o in obstacles]
        roi = obstacles_in_roi(target.position, pos, task_cfg)
        option = PUSH if roi else GRASP
        level = occlusion_level(target.position, pos, task_cfg)
        vis = visible_fraction(target, frame)
    else:
        roi, option, level, vis = [], None, "none", 0.0
    t2 = time.perf_counter()
    return FramePerception(target, obstacles, roi, option, level, vis,
                           {"detect_s": t1 - t0, "localise_s": t2 - t1, "total_s": t2 - t0})


def hidden_behind(point: np.ndarray, radius: float, frame: Frame, reach: float = 0.0,
                  margin: float = 0.004) -> bool:
    """Could a fruit last seen at `point` be hidden now: does something nearer than it cover
    the image within `reach` (m, at its distance) of where it was? With `reach` > 0 this
    allows for the fruit having been pushed while it was out of sight."""
    rows, cols, _ = world_to_pixels(point, frame.view, frame.projection, frame.width,
                                    frame.height)
    eye = camera_eye(frame.view)
    axis = -gl_matrix(frame.view)[2, :3]  # the camera looks down its −z axis
    along = float((point - eye) @ axis)
    r_px = int(np.ceil(focal_px(frame.projection, frame.height) * reach / max(along, 1e-6)))
    rc, cc = int(round(float(rows[0]))), int(round(float(cols[0])))
    r0, r1 = max(rc - r_px, 0), min(rc + r_px + 1, frame.height)
    c0, c1 = max(cc - r_px, 0), min(cc + r_px + 1, frame.width)
    if r0 >= r1 or c0 >= c1:
        return False  # out of view: nothing shows it is there
    seen = metric_depth(frame.depth[r0:r1, c0:c1], frame.near, frame.far)
    return bool((seen < along - radius - margin).any())


@dataclass(frozen=True)
class Cup:
    """The robot's own cup as the robot knows it: its pose from the arm's kinematics and its
    cavity from its geometry (`GripperConfig`)."""

    ee: np.ndarray
    """The end-effector point, the cavity's centre (3,), world frame (m)."""
    axis: np.ndarray
    """The cup's axis, unit (3,)."""
    cavity_radius: float
    floor: float
    """How far below `ee` along the axis the cavity's floor is (m)."""
    rim: float
    """How far above `ee` the rim is (m)."""
    outer_radius: float
    bottom: float
    """How far below `ee` the cup's outside bottom is (m)."""

    @classmethod
    def of(cls, ee, axis, gripper) -> Cup:
        """From the cup's pose and a `GripperConfig`."""
        bottom = gripper.height - gripper.ee_below_rim
        return cls(np.asarray(ee, dtype=float), np.asarray(axis, dtype=float),
                   gripper.cavity_radius, bottom - gripper.floor_thickness,
                   gripper.ee_below_rim, gripper.outer_radius, bottom)


    def lateral(self, point: np.ndarray) -> tuple[float, np.ndarray]:
        """(height along the axis above `ee`, the offset across it) of a point."""
        rel = np.asarray(point, dtype=float) - self.ee
        h = float(rel @ self.axis)
        return h, rel - h * self.axis


def in_cup(point: np.ndarray, radius: float, cup: Cup, before: Cup | None = None,
           margin: float = 0.003) -> np.ndarray | None:
    """Where a fruit of `radius` last seen at `point` is now if it is in the cup: its centre
    lies in the cavity (up to `margin` beyond the wall, for a fruit seen as it went in) below
    the rim, and it lay within the wall already at the cup's pose `before` (the last frame's):
    a fruit enters only through the open top, so one the cup has since come at from the side
    was pushed aside by the wall, not swallowed. It is where it was, unless the wall or the
    floor has since carried it: then it is just inside them. None if it is not in the cup.
    A camera in front of the cluster cannot see into a cup rising under it, so this is all it
    can know of a fruit the cup swallowed, and it is a great deal more than where it last
    saw it."""
    h, lateral = cup.lateral(point)
    dist = float(np.linalg.norm(lateral))
    if not (dist < cup.cavity_radius + margin and -cup.floor <= h <= cup.rim):
        return None
    if before is not None and float(np.linalg.norm(before.lateral(point)[1])) >= \
            before.cavity_radius + margin:
        return None
    room = max(cup.cavity_radius - radius, 0.0)
    if dist > room:
        lateral = lateral * (room / dist)
    h = max(h, -cup.floor + radius)
    return cup.ee + h * cup.axis + lateral


def pushed_by_cup(point: np.ndarray, radius: float, cup: Cup) -> np.ndarray | None:
    """Where a fruit of `radius` last seen at `point` is now if the cup's wall has come
    where it was (and it is not in the cup, `in_cup`): it cannot be inside the wall, so it
    has been pushed out, and the least it can have moved is to just outside the wall,
    straight away from the axis. None when the cup does not overlap it."""
    h, lateral = cup.lateral(point)
    dist = float(np.linalg.norm(lateral))
    clear = cup.outer_radius + radius
    if dist >= clear or not -cup.bottom <= h <= cup.rim:
        return None
    way = lateral / dist if dist > 1e-6 else np.cross(cup.axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(way) < 1e-6:  # the cup upright and the fruit on its axis: no way out
        return None
    way = way / np.linalg.norm(way)
    return cup.ee + h * cup.axis + clear * way


def track(previous: list[np.ndarray], seen: list[np.ndarray], frame: Frame, radius: float,
          gate: float = 0.02, reach: float = 0.03, cup: Cup | None = None,
          cup_before: Cup | None = None) -> list[np.ndarray]:
    """Obstacles now: every one seen, plus each earlier one that is not seen again but that
    is in the cup (`in_cup`: moved to where the cup's wall has carried it), or that —
    pushed out of the wall's way first if the cup now stands where it was
    (`pushed_by_cup`) — something nearer may hide — within `reach` of where it was, since the cup that hides a
    fruit is usually also pushing it — so it is most likely still there. `cup_before` is the
    cup at the last frame (`in_cup`).

    An earlier obstacle is seen again when a detection lies within `gate` (m) of it, or, one
    to one and nearest first, when a detection no earlier obstacle explains lies within
    `gate + reach` (the same fruit, moved)."""
    out = [np.asarray(s, dtype=float) for s in seen]
    prev = [np.asarray(p, dtype=float) for p in previous]
    found = {i for i, p in enumerate(prev) if any(np.linalg.norm(p - s) < gate for s in out)}
    fresh = {j for j, s in enumerate(out) if not any(np.linalg.norm(p - s) < gate for p in prev)}
    pairs = sorted((float(np.linalg.norm(prev[i] - out[j])), i, j)
                   for i in range(len(prev)) if i not in found for j in fresh)
    for d, i, j in pairs:
        if d < gate + reach and i not in found and j in fresh:
            found.add(i)
            fresh.discard(j)
    for i, p in enumerate(prev):
        if i in found:
            continue
        swallowed = None if cup is None else in_cup(p, radius, cup, cup_before)
        if swallowed is not None:
            out.append(swallowed)
            continue
        pushed = None if cup is None else pushed_by_cup(p, radius, cup)
        if pushed is not None:
            p = pushed  # then kept only if it may be hidden there, as any other
        if hidden_behind(p, radius, frame, reach):
            out.append(p)
    return out
