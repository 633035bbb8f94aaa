"""How much of each fruit the camera can see.

Two measures, for two uses:

- `mask_visibility` (ground truth, needs a rendered frame): the share of a fruit's projected
  disk that its own pixels cover in the segmentation mask. The benchmark's recall is counted
  over fruit with at least 20 % visible by this measure.
- `ray_visibility` (no rendering, cheap): rays from the camera to a fixed pattern of points on
  each fruit's silhouette disk, tested against the other fruit (spheres) and the cup (a solid
  cylinder). It bins the noise model's errors when fitting and is what `NoisyState` looks
  them up by during training, so both sides use one definition.
"""

from __future__ import annotations

import numpy as np

from vgpa_cli.perception.geometry import camera_eye, focal_px, world_to_pixels
from vgpa_cli.sim.camera import Frame

_LINK_SHIFT = 24


def _disk_pattern(n_rings: int = 4) -> np.ndarray:
    """Unit-disk sample points of equal area: a centre and rings of 6, 12, 18, … points."""
    pts = [(0.0, 0.0)]
    for k in range(1, n_rings + 1):
        rho = k / n_rings * 0.97
        m = 6 * k
        for j in range(m):
            a = 2 * np.pi * (j + 0.5 * (k % 2)) / m
            pts.append((rho * np.cos(a), rho * np.sin(a)))
    return np.asarray(pts)


_PATTERN = _disk_pattern()


def cross(a: np.ndarray, b) -> np.ndarray:
    """`np.cross` of 3-vectors along the last axis: the same products and differences in the
    same order (so the same doubles, signed zeros and NaNs included), without the ~100 µs of
    argument handling NumPy 2's Python implementation spends per call — twice per
    `ray_visibility`, which the noisy observer runs at every training step."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast(a0, b0).shape + (3,))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _ray_sphere(origin: np.ndarray, dirs: np.ndarray, centre: np.ndarray, r: float) -> np.ndarray:
    """Nearest positive hit distance along each unit ray, inf where it misses."""
    oc = origin - centre
    b = dirs @ oc
    c = float(oc @ oc) - r * r
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _ray_cylinder(origin: np.ndarray, dirs: np.ndarray, base: np.ndarray, axis: np.ndarray,
                  radius: float, length: float) -> np.ndarray:
    """Entry distance of each ray into a solid finite cylinder (base point, unit axis)."""
    oc = origin - base
    d_par = dirs @ axis
    o_par = float(oc @ axis)
    d_perp = dirs - np.outer(d_par, axis)
    o_perp = oc - o_par * axis
    a = (d_perp * d_perp).sum(axis=1)
    b = d_perp @ o_perp
    c = float(o_perp @ o_perp) - radius * radius
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    h = o_par + t_side * d_par
    side = np.where((disc >= 0) & (a > 1e-12) & (t_side > 0) & (h >= 0) & (h <= length),
                    t_side, np.inf)
    out = side
    for plane in (0.0, length):  # the floor and the rim plane (an open rim still occludes
        with np.errstate(divide="ignore", invalid="ignore"):  # the far wall behind it)
            t_cap = (plane - o_par) / d_par
            p = oc + t_cap[:, None] * dirs  # rays parallel to the caps give inf/nan: no hit
            rad = np.linalg.norm(p - np.outer(p @ axis, axis), axis=1)
            cap = np.where((t_cap > 0) & (rad <= radius), t_cap, np.inf)
        out = np.minimum(out, cap)
    return out


def ray_visibility(eye, centres, radii, cup: tuple[np.ndarray, np.ndarray, float, float, float]
                   | None = None) -> np.ndarray:
    """Visible share of each fruit (spheres `centres`, `radii`) seen from `eye`.

    `cup` = (end-effector point, unit axis, outer radius, depth below the ee point of the cup
    bottom, height above it of the rim), or None. Returns one fraction per fruit.

    All N fruit × P pattern rays are tested against all N spheres (and the cup) in one batch:
    `NoisyState` calls this at every training step, and the per-fruit Python loop it replaces
    cost more than the physics step."""
    eye = np.asarray(eye, dtype=float)
    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    n = len(centres)
    if n == 0:
        return np.ones(0)
    fwd = centres - eye
    dist = np.linalg.norm(fwd, axis=1)
    fwd = fwd / dist[:, None]
    u = cross(fwd, [0.0, 0.0, 1.0])
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
    v = cross(u, fwd)
    pts = (centres[:, None, :] + radii[:, None, None]
           * (_PATTERN[None, :, :1] * u[:, None, :] + _PATTERN[None, :, 1:] * v[:, None, :]))
    dirs = pts - eye
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)              # (N, P, 3)
    oc = eye - centres                                                # (N, 3)
    b = np.einsum("ipk,jk->ipj", dirs, oc)                            # (N, P, N)
    c = (oc * oc).sum(axis=1) - radii * radii                         # (N,)
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hits = np.where((disc >= 0) & (t > 0), t, np.inf)                # ray of i vs sphere j
    own = np.diagonal(hits, axis1=0, axis2=2).T                       # (N, P)
    own = np.where(np.isfinite(own), own, dist[:, None])  # a sample at the very rim
    others = hits.copy()
    idx = np.arange(n)
    others[idx, :, idx] = np.inf
    blocked = (others < own[:, :, None]).any(axis=2)
    if cup is not None:
        ee, axis, radius, below, above = cup
        axis = np.asarray(axis, dtype=float)
        base = np.asarray(ee, dtype=float) - below * axis
        t_cup = _ray_cylinder(eye, dirs.reshape(-1, 3), base, axis, radius, below + above)
        blocked |= t_cup.reshape(n, -1) < own
    return 1.0 - blocked.mean(axis=1)


def mask_visibility(frame: Frame, uid: int, centre, radius: float) -> float:
    """Share of the fruit's projected disk covered by its own pixels in the segmentation mask
    (its own peduncle, above the disk, is not counted; anything in front of it is occlusion).
    Ground truth: it projects through the view that rendered the frame, not the calibrated one
    perception believes under a camera-pose shift."""
    view = frame.render_view
    rows, cols, _ = world_to_pixels(centre, view, frame.projection, frame.width, frame.height)
    dist = float(np.linalg.norm(np.asarray(centre) - camera_eye(view)))
    r_px = focal_px(frame.projection, frame.height) * radius / max(dist, 1e-6)
    rc, cc = float(rows[0]), float(cols[0])
    r0, r1 = int(np.floor(rc - r_px)), int(np.ceil(rc + r_px)) + 1
    c0, c1 = int(np.floor(cc - r_px)), int(np.ceil(cc + r_px)) + 1
    rr, ccg = np.mgrid[r0:r1, c0:c1]
    disk = (rr - rc) ** 2 + (ccg - cc) ** 2 <= r_px * r_px
    inside = disk & (rr >= 0) & (rr < frame.height) & (ccg >= 0) & (ccg < frame.width)
    total = int(disk.sum())
    if total == 0:
        return 0.0
    seg = frame.segmentation[rr[inside], ccg[inside]]
    mine = ((seg & ((1 << _LINK_SHIFT) - 1)) == uid) & (seg >= 0)
    return float(mine.sum()) / total
