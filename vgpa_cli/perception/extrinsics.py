"""The camera calibrates itself from the robot's own cup (and the gutter it hangs under).

The cup's pose is known from the arm's kinematics and the gutter is fixed structure whose
pose is known as built (`World.known_boxes`): both are exact unions of boxes. The frame's
depth pixels are back-projected through the view the robot believes in (`Frame.view`, the
nominal calibration), and those near either part are registered against the faces of those
boxes the camera can see, in three stages:

1. the gutter's underside and front face are found as the two largest planes among its
   points (RANSAC) and turned and moved onto their faces: the three rotations and the two
   translations across the gutter, with no point correspondences, which a knock of
   several centimetres confuses;
2. the cup's points fix the one translation the gutter leaves open, along it;
3. all points refine all six directions: Gauss–Newton on each point's distance to its
   nearest visible face (exact and analytic: a clamp in the face's frame, not a sampled
   model), a Cauchy loss whose scale shrinks as the fit converges (fruit, stems and depth
   noise count for little), each step inside a trust region.

Without the cup in view, or when the fit is poor, the nominal view is kept and the reason
said (`Calibration.reason`, one of `FAILURES`). The result is a rigid motion T of the world
that carries each point back-projected through the nominal view to where it really is; the
corrected view is V·T⁻¹, and every back-projection after it goes through that view.

Why numpy and not Open3D: `open3d-cpu` installs from PyPI here (a 105 MB wheel, 321 MB
unpacked, and it pulls dash, flask and ipywidgets), and its point-to-plane ICP wants a
sampled target cloud with normals and a KD-tree; with the model a dozen boxes the exact
closest point is a clamp, and the whole Gauss–Newton step is a 6×6 solve (~40 lines).
OpenCV's solvePnP needs 2-D/3-D correspondences the round cup does not give (its rim is a
circle: any rotation about its axis fits).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from vgpa_cli.perception.geometry import camera_eye, gl_matrix, pixels_to_world
from vgpa_cli.sim.camera import NO_RETURN, Frame

FAILURES = ("cup_out_of_view", "too_few_points", "poor_fit", "implausible")
"""Why a calibration kept the nominal view, in the order they are tested:
`cup_out_of_view` — too few depth points near the cup's known pose even before fitting (it
is outside the image or hidden); `too_few_points` — after the fit, too few cup points agree
with the model; `poor_fit` — the points that agree are too far off it (the model does not
explain the image); `implausible` — the correction is larger than any knock it is meant
for."""


@dataclass(frozen=True)
class CalibrationConfig:
    """How the cup calibration samples, fits and judges (fixed numbers, measured in
    `benchmarks/camera_calibration.py`; not world settings)."""

    stride: int = 2
    """Use every `stride`-th pixel in rows and columns (the fit has thousands of points)."""
    reach: float = 0.08
    """Points farther than this from every known part (its bounding box, then its visible
    faces), at the nominal pose, are not used (m): the knock moves points by at most ~5 cm
    there (2 cm per axis and 3° at 0.3–0.5 m)."""
    scales: tuple[float, ...] = (0.02, 0.01, 0.005, 0.0025, 0.0012, 0.0012, 0.0012)
    """The Cauchy loss's scales (m), one round of Gauss–Newton steps each: the cup's stage
    runs the first three, the joint refinement the third on (all of them when the gutter's
    faces are not both in view)."""
    max_gutter_points: int = 600
    """At most about this many gutter points go into the fit (a regular share of them)."""
    ransac_trials: int = 40
    plane_tol: float = 0.004
    """RANSAC for the gutter's faces: trials per plane, and how near a point must lie (m)."""
    min_plane_points: int = 60
    plane_match_deg: float = 15.0
    """A plane found is a face of the gutter when their normals are this close (deg)."""
    gate: float = 4.0
    """Points with |residual| above this × the stage's scale get no weight at all."""
    iterations: int = 6
    """Gauss–Newton steps per stage at most."""
    max_step: float = 0.005
    max_turn_deg: float = 1.0
    """A Gauss–Newton step moves at most this far and turns at most this much (a trust
    region: the nearest faces found are right only near the pose they were found at)."""
    min_cup_points: int = 40
    """Sampled points on the cup needed to fit (at stride 2 a cup in full view gives ~500)."""
    inlier: float = 0.004
    """A point agrees with the model when its distance is below this (m)."""
    max_rms: float = 0.003
    """The fit is poor when the agreeing points' RMS distance exceeds this (m); rendered
    depth is exact to ~0.05 mm, a 3 mm depth noise gives ~2.2 mm within the gate."""
    max_translation: float = 0.08
    max_rotation_deg: float = 10.0
    """A correction above either is no knock the camera can have had: implausible."""


@dataclass
class Calibration:
    """What one calibration found: the view to back-project through, and how good it was."""

    view: tuple[float, ...]
    """Column-major view matrix: the corrected one, or the nominal one when `ok` is False."""
    ok: bool
    reason: str | None = None
    """None when `ok`; else one of `FAILURES`."""
    rms_mm: float = float("nan")
    """RMS point-to-model distance of the agreeing points (the fit's residual)."""
    cup_points: int = 0
    gutter_points: int = 0
    """Sampled points agreeing with each part of the model."""
    correction_mm: float = 0.0
    correction_deg: float = 0.0
    """How far the estimate moved the camera's eye from the nominal one, and turned it."""
    seconds: float = 0.0
    step: int = 0
    """The control step of the frame it was fitted on."""
    transform: np.ndarray = field(default_factory=lambda: np.eye(4), repr=False)
    """T (4×4, world → world): nominal back-projection → where the point really is."""

    def record(self) -> dict:
        """What a trial stores (JSON-able)."""
        def num(x: float, nd: int) -> float | None:
            return None if not math.isfinite(x) else round(float(x), nd)
        return {"ok": self.ok, "reason": self.reason, "rms_mm": num(self.rms_mm, 3),
                "cup_points": self.cup_points, "gutter_points": self.gutter_points,
                "correction_mm": num(self.correction_mm, 2),
                "correction_deg": num(self.correction_deg, 3),
                "ms": num(1e3 * self.seconds, 1), "step": self.step}


# ---------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class FaceModel:
    """The faces of the known boxes the camera can see: those turned towards the eye and not
    buried in another box of the same body (a cup wall piece's ends lie inside its
    neighbours); stacked for vectorised closest-point queries. A box's far faces must go:
    the gutter's top is 6 cm above its underside, and points of a badly knocked view that
    fell inside the box would otherwise be matched to it."""

    centres: np.ndarray
    """(F, 3)."""
    frames: np.ndarray
    """(F, 3, 3): rows u, v, n — the face's in-plane axes and its outward normal."""
    halves: np.ndarray
    """(F, 2): half sizes along u and v."""
    is_cup: np.ndarray
    """(F,) bool."""

    @classmethod
    def of(cls, boxes, eye) -> FaceModel:
        """From `World.known_boxes()` (anything with centre, rotation, half_extents, part),
        seen from `eye` (3,)."""
        eye = np.asarray(eye, dtype=float)
        centres, frames, halves, cup = [], [], [], []
        for i, b in enumerate(boxes):
            rot, h = np.asarray(b.rotation, dtype=float), np.asarray(b.half_extents, float)
            for k in range(3):
                u, v = (k + 1) % 3, (k + 2) % 3
                for sign in (1.0, -1.0):
                    n = sign * rot[:, k]
                    c = np.asarray(b.centre, dtype=float) + h[k] * n
                    if n @ (eye - c) <= 0.0:
                        continue
                    if any(_inside(c, o) for j, o in enumerate(boxes)
                           if j != i and o.part == b.part):
                        continue
                    centres.append(c)
                    frames.append(np.stack([rot[:, u], rot[:, v], n]))
                    halves.append((h[u], h[v]))
                    cup.append(b.part == "cup")
        return cls(np.array(centres), np.array(frames), np.array(halves), np.array(cup))


def _near_boxes(points: np.ndarray, boxes, reach: float) -> np.ndarray:
    """Points within `reach` of the axis-aligned bounding box of `boxes` (a cheap gate)."""
    if not boxes:
        return np.zeros(len(points), dtype=bool)
    corners = np.array([np.asarray(b.centre) + np.asarray(b.rotation)
                        @ ((2.0 * np.array(s) - 1.0) * np.asarray(b.half_extents))
                        for b in boxes for s in np.ndindex(2, 2, 2)])
    lo, hi = corners.min(axis=0) - reach, corners.max(axis=0) + reach
    return ((points >= lo) & (points <= hi)).all(axis=1)


def _inside(point: np.ndarray, box, margin: float = 1e-4) -> bool:
    q = np.asarray(box.rotation, dtype=float).T @ (point - np.asarray(box.centre, dtype=float))
    return bool((np.abs(q) < np.asarray(box.half_extents, dtype=float) - margin).all())


def nearest_face(points: np.ndarray, model: FaceModel
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each point (N, 3), the nearest visible face: (distance to it, signed distance to
    its plane — positive in front — its outward normal, its index)."""
    # (N, F) arrays per axis: elementwise work on small last axes is what costs in numpy
    qu = points @ model.frames[:, 0].T - np.einsum("fi,fi->f", model.frames[:, 0], model.centres)
    qv = points @ model.frames[:, 1].T - np.einsum("fi,fi->f", model.frames[:, 1], model.centres)
    qn = points @ model.frames[:, 2].T - np.einsum("fi,fi->f", model.frames[:, 2], model.centres)
    du = np.maximum(np.abs(qu) - model.halves[:, 0], 0.0)
    dv = np.maximum(np.abs(qv) - model.halves[:, 1], 0.0)
    dist2 = du * du + dv * dv + qn * qn
    f = np.argmin(dist2, axis=1)
    idx = np.arange(len(points))
    return np.sqrt(dist2[idx, f]), qn[idx, f], model.frames[f, 2], f


# ---------------------------------------------------------------------------- the fit
def calibrate(frame: Frame, boxes, cfg: CalibrationConfig | None = None,
              step: int = 0) -> Calibration:
    """Estimate the camera's extrinsic correction from `frame` and the known `boxes`."""
    cfg = cfg or CalibrationConfig()
    t0 = time.perf_counter()

    def done(cal: Calibration) -> Calibration:
        cal.seconds = time.perf_counter() - t0
        cal.step = step
        return cal

    def failed(reason: str, **kw) -> Calibration:
        return done(Calibration(view=tuple(frame.view), ok=False, reason=reason, **kw))

    s = cfg.stride
    depth = frame.depth[::s, ::s]
    rows, cols = np.nonzero(depth < NO_RETURN)
    x = pixels_to_world(rows * s, cols * s, depth[rows, cols], frame.view, frame.projection,
                        frame.width, frame.height)
    model = FaceModel.of(boxes, camera_eye(frame.view))
    # candidates near each part's bounding box; the gutter gives far more points than the
    # fit needs (it is planar), so only a regular share of its candidates is kept
    fixed = [b for b in boxes if b.part != "cup"]
    in_cup = _near_boxes(x, [b for b in boxes if b.part == "cup"], cfg.reach)
    in_fixed = _near_boxes(x, fixed, cfg.reach) & ~in_cup
    keep = max(1, int(np.ceil(in_fixed.sum() / cfg.max_gutter_points)))
    x = np.r_[x[in_cup], x[np.flatnonzero(in_fixed)[::keep]]]
    dist, _, _, f = nearest_face(x, model)
    x, on_cup = x[dist < cfg.reach], model.is_cup[f[dist < cfg.reach]]
    if int(on_cup.sum()) < cfg.min_cup_points:
        return failed("cup_out_of_view")
    pose = _planes_pose(x[~on_cup], model, camera_eye(frame.view), cfg)
    if pose is not None:
        # 2. the cup alone, along the gutter: the one translation its planes leave open
        along = max(fixed, key=lambda b: float(np.max(b.half_extents)))
        axis = np.asarray(along.rotation)[:, int(np.argmax(along.half_extents))]
        pose = _fit(x[on_cup], model, pose, cfg.scales[:3], np.r_[axis, 0, 0, 0][:, None], cfg)
        scales = cfg.scales[2:]
    else:  # the gutter's two faces not both in view: the cup alone must fix everything
        pose, scales = (np.eye(3), np.zeros(3)), cfg.scales
    # 3. everything together, every direction, down to the finest scale
    rot, trans = _fit(x, model, pose, scales, np.eye(6), cfg)
    p = x @ rot.T + trans
    dist, r, _, f = nearest_face(p, model)
    agree = dist < cfg.inlier
    cup = int((agree & model.is_cup[f]).sum())
    gutter = int((agree & ~model.is_cup[f]).sum())
    rms = float(np.sqrt(np.mean(r[agree] ** 2))) if agree.any() else float("nan")
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = rot, trans
    view = corrected_view(frame.view, transform)
    moved = float(np.linalg.norm(camera_eye(view) - camera_eye(frame.view)))
    turned = rotation_angle_deg(rot)
    stats = dict(rms_mm=1e3 * rms, cup_points=cup, gutter_points=gutter,
                 correction_mm=1e3 * moved, correction_deg=turned)
    if cup < cfg.min_cup_points:
        return failed("too_few_points", **stats)
    if not rms <= cfg.max_rms:
        return failed("poor_fit", **stats)
    if moved > cfg.max_translation or turned > cfg.max_rotation_deg:
        return failed("implausible", **stats)
    return done(Calibration(view=view, ok=True, transform=transform, **stats))


def _planes_pose(x: np.ndarray, model: FaceModel, eye: np.ndarray, cfg: CalibrationConfig
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """1. The fixed structure's faces are planes, and a knock moves a plane to a plane: find
    the two largest planes among its points (RANSAC, then least squares), match each to the
    visible face whose normal is nearest (a knock turns normals by a few degrees, the
    gutter's faces are 90° apart), and take the rotation that turns the planes' normals onto
    the faces' and the least translation that moves them onto the faces. This needs no
    correspondences, which a knock of several centimetres confuses: in the believed view the
    underside's points lie inside the gutter, nearer its front face. None unless two planes
    are found and matched."""
    faces = np.flatnonzero(~model.is_cup)
    rng = np.random.default_rng(0)  # a frame's answer must not change from run to run
    found: list[tuple[np.ndarray, np.ndarray, int]] = []
    rest = x
    for _ in range(2):
        plane = _ransac_plane(rest, rng, cfg)
        if plane is None:
            break
        n, mu, inl = plane
        if n @ (eye - mu) < 0:  # orient towards the camera, as the faces' outward normals are
            n = -n
        cos = model.frames[faces, 2] @ n
        k = int(np.argmax(cos))
        if cos[k] < math.cos(math.radians(cfg.plane_match_deg)) or any(
                f == faces[k] for _, _, f in found):
            break
        found.append((n, mu, int(faces[k])))
        rest = rest[~inl]
    if len(found) < 2:
        return None
    seen = np.array([n for n, _, _ in found])
    want = model.frames[[f for _, _, f in found], 2]
    seen = np.r_[seen, np.cross(seen[0], seen[1])[None]]
    want = np.r_[want, np.cross(want[0], want[1])[None]]
    u, _, vt = np.linalg.svd(seen.T @ want)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rot = vt.T @ fix @ u.T
    # each plane's centroid, turned, moved onto its face: m·(R·μ + t) = m·c_f (taken at the
    # points themselves: an offset taken at the world's origin, a metre away, would turn
    # the normal's small error into centimetres)
    m = want[:2]
    rhs = np.array([m[i] @ (model.centres[f] - rot @ mu) for i, (_, mu, f) in enumerate(found)])
    trans = np.linalg.lstsq(m, rhs, rcond=None)[0]
    return rot, trans


def _ransac_plane(x: np.ndarray, rng: np.random.Generator, cfg: CalibrationConfig
                  ) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The plane most points lie on: (unit normal, the centroid of its points, inlier mask)."""
    if len(x) < cfg.min_plane_points:
        return None
    best = None
    for _ in range(cfg.ransac_trials):
        a, b, c = x[rng.choice(len(x), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            continue
        n /= norm
        inl = np.abs(x @ n - n @ a) < cfg.plane_tol
        if best is None or inl.sum() > best.sum():
            best = inl
    if best is None or best.sum() < cfg.min_plane_points:
        return None
    inl = best
    for _ in range(3):  # least squares on the inliers, which then are the points near it
        q = x[inl]
        mu = q.mean(axis=0)
        n = np.linalg.svd(q - mu, full_matrices=False)[2][2]
        inl = np.abs((x - mu) @ n) < cfg.plane_tol
    return n, mu, inl


def _fit(x: np.ndarray, model: FaceModel, pose: tuple[np.ndarray, np.ndarray],
         scales, free: np.ndarray, cfg: CalibrationConfig) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Newton on the point-to-plane distances of `x` moved by `pose` = (R, t), with a
    Cauchy loss of each scale in turn (points beyond `gate` × scale get no weight), moving
    only along the columns of `free` (6 × k: translation, then rotation about the points'
    centroid)."""
    rot, trans = pose
    mu = x.mean(axis=0)
    for scale in scales:
        for _ in range(cfg.iterations):
            p = x @ rot.T + trans
            dist, r, n, _ = nearest_face(p, model)
            w = np.where(dist < cfg.gate * scale, 1.0 / (1.0 + (r / scale) ** 2), 0.0)
            jac = np.c_[n, np.cross(p - mu, n)] @ free
            hess = (jac * w[:, None]).T @ jac
            eta = np.linalg.lstsq(hess + 1e-12 * np.eye(len(hess)),
                                  -(jac * w[:, None]).T @ r, rcond=None)[0]
            delta = free @ eta
            # a trust region: correspondences are only good near where they were found
            big = max(np.linalg.norm(delta[:3]) / cfg.max_step, np.linalg.norm(delta[3:])
                      / math.radians(cfg.max_turn_deg), 1.0)
            delta = delta / big
            dr = _rotvec(delta[3:])
            rot = dr @ rot
            trans = dr @ (trans - mu) + mu + delta[:3]
            if np.linalg.norm(delta[:3]) < 2e-5 and np.linalg.norm(delta[3:]) < 5e-5:
                break
    return rot, trans


def corrected_view(view, transform: np.ndarray) -> tuple[float, ...]:
    """The view matrix V·T⁻¹ (column-major) that back-projects where V·T would have: the
    believed view corrected by the world motion `transform`."""
    v = gl_matrix(view) @ np.linalg.inv(transform)
    return tuple(float(a) for a in v.T.reshape(-1))


def pose_error(view, true_view) -> tuple[float, float]:
    """(eye distance in mm, rotation angle in degrees) between two view matrices."""
    a, b = gl_matrix(view), gl_matrix(true_view)
    mm = 1e3 * float(np.linalg.norm(camera_eye(view) - camera_eye(true_view)))
    return mm, rotation_angle_deg(a[:3, :3] @ b[:3, :3].T)


def rotation_angle_deg(rot: np.ndarray) -> float:
    """The angle of a rotation matrix (atan2 of its sine and cosine parts: exact near 0°,
    where arccos of the trace loses half its digits)."""
    sin = 0.5 * float(np.linalg.norm([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0],
                                      rot[1, 0] - rot[0, 1]]))
    cos = (float(np.trace(rot)) - 1.0) / 2.0
    return math.degrees(math.atan2(sin, cos))


def _rotvec(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation by |w| about w."""
    a = float(np.linalg.norm(w))
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * kx + (1.0 - math.cos(a)) * kx @ kx
